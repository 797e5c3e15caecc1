# Seed paper eq. 1: L = ||p - p_hat|| + beta ||q - q_hat|| on NORMALISED positions
# ([-1, 1] per axis, the network's targets) and unit quaternions, hemisphere-consistent.
kind: fixed
beta: 30.0
