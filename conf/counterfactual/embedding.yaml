# Counterfactual scores r_j from MiniLM features + a logistic regression fitted on fit_split:
# see gala_core/scene/counterfactual.py for the features and why.
defaults:
  - _common
  - _self_
backend: embedding
C: 0.1                        # inverse L2 strength of the logistic regression
# A sentence matching one of these (after the first) starts the task's goal section.
goal_markers: ["the goal is", "goal", "ensure"]
# Words that introduce something extra in a description sentence.
additive_cues: ["also", "additionally", "another", "extra", "as well"]
# abnormality = max cos to abnormal anchors - max cos to normal anchors of "something that is <attr>".
abnormal_anchors:
  - "something broken, burnt, dirty, stained or spoiled"
  - "something frozen, wet, dusty or damaged"
normal_anchors:
  - "something clean, ordinary and in its usual place"
