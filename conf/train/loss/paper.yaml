# The seed paper's eq. 1 as written: L = ||p - p_hat|| + beta ||q - q_hat|| with p in the
# NORMALISED units the network regresses ([-1, 1] per axis over the training range), so
# beta = 30 weighs a different length on every dataset and axis (1 m along x / y / z of
# the built-in tank 1 costs as much as about 19 / 13 / 38 deg; of the simulator 3.8 / 1.9
# / 3.8 deg). Kept to reproduce the paper and earlier uwpose results: `loss=paper`.
kind: fixed
position_units: normalised
beta: 30.0
# The variance head (model.uncertainty, docs/uncertainty.md): its NLL on the DETACHED
# pose residuals, added with this weight; it trains the variance layer only.
uncertainty_weight: 1.0
uncertainty_nll: gaussian  # gaussian | laplace
