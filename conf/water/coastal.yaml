# Jerlov 3C coastal water, measured a and b, from Jerlov's tables. R, G, B; 1/m.
name: coastal
description: Jerlov 3C coastal water, measured coefficients
a: [0.268, 0.132, 0.200]
b: [0.627, 0.654, 0.686]
g: 0.85
backscatter_retained: 0.5
particles_per_m3: 60          # suspended particles ("marine snow"), specks lit by the lamps
