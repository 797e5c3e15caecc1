# Jerlov IB, measured a and b, from Jerlov's tables. R, G, B; 1/m.
name: ib
description: Jerlov IB open ocean, measured coefficients
a: [0.227, 0.052, 0.041]
b: [0.118, 0.125, 0.135]
g: 0.85
backscatter_retained: 0.5
particles_per_m3: 5          # suspended particles ("marine snow"), specks lit by the lamps
