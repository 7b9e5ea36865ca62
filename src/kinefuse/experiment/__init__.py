"""`kinefuse experiment`: the paper's comparison end to end, the layer above every other (it generates data,
trains, evaluates the trackers and drives the manipulation policy): `pipeline.run_experiment`, the stage
cache (`stages`), the report (`report`)."""
