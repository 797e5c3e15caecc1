# Turbid tank water: Jerlov 5C beam attenuation c = 1.45 / 1.38 / 1.58 (R, G, B; 1/m),
# between 3C and 9C as the notes place a turbid tank. Only c is tabulated for 5C: it is
# split into a and b with the single-scattering albedo b/c of 3C (.70 / .83 / .77).
name: turbid
description: turbid tank water (Jerlov 5C attenuation, 3C albedo)
a: [0.435, 0.235, 0.363]
b: [1.015, 1.145, 1.217]
g: 0.85
backscatter_retained: 0.5
particles_per_m3: 250          # suspended particles ("marine snow"), specks lit by the lamps
