"""Paper section 6: cross-validation of synthesized motion.

- :mod:`facedyn.evaluate.params`: the evaluation's parameters (the config's ``evaluate:``);
- :mod:`facedyn.evaluate.split`: which frames of a clip train and which test;
- :mod:`facedyn.evaluate.metrics`: metrics against the tracked truth;
- :mod:`facedyn.evaluate.scores`: scores of sampled motion (energy, variogram, coverage, PIT);
- :mod:`facedyn.evaluate.baselines`: mean shape, nearest neighbour, lagged ridge, ARX, N4SID;
- :mod:`facedyn.evaluate.protocol`: the paper's protocol on one test part;
- :mod:`facedyn.evaluate.bootstrap`: paired bootstrap intervals;
- :mod:`facedyn.evaluate.claims`: the paper's claims as measured statements;
- :mod:`facedyn.evaluate.summary`: the methods compared across datasets;
- :mod:`facedyn.evaluate.truth`: the identified model against the demo clip's system.
"""
