# The default: L = ||p - p_hat|| + beta ||q - q_hat||, the seed paper's eq. 1 with p in
# METRES (the per-axis [-1, 1] network outputs scaled back by each axis's half range), so
# beta means the same on every dataset: 1 m of position error costs as much as
# 4 asin(1 / (2 beta)) of orientation error (beta 1: 120 deg, about 1.2 deg per cm; an
# orientation error of theta shifts the view of a wall 1 m away like a 1.7 cm/deg move).
# beta 1 won the ablation on every built-in dataset (docs/recipe.md: beta 3 and 10 were
# worse in position and no better in orientation; 10 diverged on tank 2).
# The paper's normalised-unit loss with beta 30: `loss=paper`.
kind: fixed
position_units: metric
beta: 1.0
