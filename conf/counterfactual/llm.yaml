# The paper's path: a local chat model scores each attribute, prompt P_cf.
# dvc exp run -S counterfactual=llm -S counterfactual.model=/path/to/model
defaults:
  - _common
  - _self_
backend: llm
model: null                   # local transformers folder (causal LM or image-text-to-text)
kind: auto                    # auto | causal | image-text-to-text
device: cpu
dtype: auto
batch_size: 8
max_new_tokens: 8
chat_template: true
trust_remote_code: false
use_frames: false             # image-text-to-text models: also show the instance's frames
# Prompt P_cf: {task} the instance's task description, {object} the label,
# {attribute} the attribute as a phrase ("the cookie that is burnt").
prompt: |-
  Task: {task}
  In this scene: {attribute}.
  How unusual or counterfactual is this for the task, from 0 (completely normal) to 1 (clearly a counterfactual twist)? Answer with one number.
  Score:
retry_suffix: |-

  Reply with a single number between 0 and 1, nothing else.
