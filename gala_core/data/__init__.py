"""The data layer: BDDL problems, plan text, dataset adapters, artifact schemas and I/O."""
