# The default: L = ||p - p_hat|| + beta ||q - q_hat||, the seed paper's eq. 1 with p in
# METRES (the per-axis [-1, 1] network outputs scaled back by each axis's half range), so
# beta means the same on every dataset: 1 m of position error costs as much as
# 4 asin(1 / (2 beta)) of orientation error (beta 3: 38.4 deg; 1 cm ~ 0.38 deg).
# The paper's normalised-unit loss with beta 30: `loss=paper`.
kind: fixed
position_units: metric
beta: 3.0
