# Very turbid water: Jerlov 9C beam attenuation c = 3.08 / 3.81 / 5.33 (R, G, B; 1/m),
# split into a and b with the albedo b/c of 3C (.70 / .83 / .77). The endpoint of --turbidity 1.
name: very_turbid
description: very turbid water (Jerlov 9C attenuation, 3C albedo)
a: [0.924, 0.648, 1.226]
b: [2.156, 3.162, 4.104]
g: 0.85
backscatter_retained: 0.5
particles_per_m3: 800          # suspended particles ("marine snow"), specks lit by the lamps
