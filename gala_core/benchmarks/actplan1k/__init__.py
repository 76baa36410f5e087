"""ActPlan-1K: reading the public release (``dataset``); plans run in the shared BDDL simulator
and Corr is the learned judge fitted on its human labels."""
