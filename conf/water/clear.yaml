# Clear tank water, between pure water and Jerlov IB, after Jerlov's tables.
# Channels R, G, B = 600, 525, 450 nm; coefficients in 1/m.
# beta_D (direct signal) defaults to c = a + b; beta_B (backscatter) to
# a + backscatter_retained * b; set either explicitly to override (uwpose.synth.water).
name: clear
description: filtered tank water, between pure water and Jerlov IB
a: [0.2245, 0.047, 0.026]   # absorption: mean of pure water (.222/.042/.011) and IB (.227/.052/.041)
b: [0.059, 0.0625, 0.0675]  # scattering: half of IB (.118/.125/.135), filtered water
g: 0.85                     # Henyey-Greenstein asymmetry (forward-peaked, as in the ocean)
backscatter_retained: 0.5
particles_per_m3: 0          # suspended particles ("marine snow"), specks lit by the lamps
