# The default: L = ||p - p_hat|| + beta ||q - q_hat||, the seed paper's eq. 1 with p in
# METRES (the per-axis [-1, 1] network outputs scaled back by each axis's half range), so
# beta means the same on every dataset: 1 cm of position error costs as much as
# 4 asin(0.01 / (2 beta)) of orientation error (beta 0.5: 2.3 deg; beta 1: 1.15 deg).
# Both terms are norms, not squares: each pushes the network with a constant gradient
# of size 1 and beta, so beta is how much of the push goes to orientation.
# beta 0.5 won on validation (docs/recipe.md, "Beta below 1"): against beta 1 it halved
# poselstm_resnet50's tank 2 error (8.7 -> 4.0 cm) and helped or matched every other cell
# measured; beta 3 and 10 were worse in position and no better in orientation.
# The paper's normalised-unit loss with beta 30: `loss=paper`.
kind: fixed
position_units: metric
beta: 0.5
# The variance head (model.uncertainty, docs/uncertainty.md): its NLL on the DETACHED
# pose residuals, added with this weight; it trains the variance layer only.
uncertainty_weight: 1.0
uncertainty_nll: gaussian  # gaussian | laplace
