# The paper's path: a local chat model labels each hyperedge, z_i = M_LLM(L_i; P).
# dvc exp run -S area_label=llm -S area_label.model=/path/to/model
defaults:
  - _taxonomy
  - _self_
backend: llm
model: null                   # local transformers folder (causal LM or image-text-to-text)
kind: auto                    # auto | causal | image-text-to-text
device: cpu
dtype: auto
batch_size: 8
max_new_tokens: 8
chat_template: true           # wrap the prompt in the tokenizer's chat template when it has one
trust_remote_code: false
free_text: false              # keep an answer outside the taxonomy as free text instead of unparsable
# Prompt P: {labels} the members' distinct labels, {areas} the taxonomy.
prompt: |-
  These objects were seen together in one part of a home: {labels}.
  Which area of the home is it? Answer with exactly one of: {areas}.
  Area:
retry_suffix: |-

  Reply with only the area name from the list, nothing else.
