# Kendall and Cipolla 2017: L = Lp exp(-s_x) + s_x + Lq exp(-s_q) + s_q, s_x and s_q learned;
# Lp in metres (position_units: normalised for the per-axis [-1, 1] units).
kind: learned
position_units: metric
s_x: 0.0
s_q: -3.0
# The variance head (model.uncertainty, docs/uncertainty.md): its NLL on the DETACHED
# pose residuals, added with this weight; it trains the variance layer only.
uncertainty_weight: 1.0
uncertainty_nll: gaussian  # gaussian | laplace
