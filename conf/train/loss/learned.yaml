# Kendall and Cipolla 2017: L = Lp exp(-s_x) + s_x + Lq exp(-s_q) + s_q, s_x and s_q learned;
# Lp in metres (position_units: normalised for the per-axis [-1, 1] units).
kind: learned
position_units: metric
s_x: 0.0
s_q: -3.0
