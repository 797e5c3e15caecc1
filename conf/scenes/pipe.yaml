# The simulator scene of Peng et al. (2024): a vertical pipe standing on a textured
# seabed, inspected on a spiral. Primitives, layers and markers: uwpose/synth/scene.py.
#
# The pipe is round, so the view must tell the azimuth from other cues: a slow
# colour ramp and paint marks around the pipe, growth patches, clamps with bolt
# blocks and anodes at fixed azimuths, paint rings every 0.5 m (height), and
# structures on the seabed all around (a second pile, a crossing pipeline, blocks,
# boulders) that the camera sees behind and below the pipe.
name: pipe
world_frame_name: simulator
world_frame: >-
  simulator: right-handed, z up, origin at the foot of the pipe on the seabed,
  pipe axis along z (m)
texels_per_metre: 200

lighting:
  ambient:                    # daylight from 12 m above, through the water
    colour: [0.85, 0.95, 1.0]
    irradiance: 1.6
    from_above: 0.8
    surface_z: 12.0
    veil_gain: 0.3
  caustics: {strength: 0.0, period_m: 0.6, speed_mps: 0.1}
  emission_colour: [1.0, 1.0, 1.0]

objects:
  - name: seabed
    type: rect
    origin: [-9.0, -9.0, 0.0]
    u: [18.0, 0.0, 0.0]
    v: [0.0, 18.0, 0.0]
    caustics: true
    texels_per_metre: 60
    texture:
      base: [0.62, 0.56, 0.42]
      layers:
        - {kind: gradient, axis: u, colours: [[0.7, 0.55, 0.35], [0.55, 0.6, 0.5], [0.75, 0.7, 0.55]], opacity: 0.5}
        - {kind: gradient, axis: v, colours: [[0.5, 0.45, 0.5], [0.7, 0.65, 0.45], [0.45, 0.5, 0.4]], opacity: 0.35}
        - {kind: stripes, axis: u, period: 0.35, width: 0.12, colour: [0.4, 0.35, 0.26], warp: 0.3, warp_scale: 1.5, opacity: 0.6}
        - {kind: blobs, count: 140, radius: [0.2, 0.7], palette: [[0.25, 0.35, 0.15], [0.35, 0.28, 0.2], [0.8, 0.78, 0.65], [0.15, 0.15, 0.12]], roughness: 0.5, opacity: 0.8}
        - {kind: shapes, count: 60, size: [0.3, 0.8], palette: [[0.85, 0.85, 0.8], [0.2, 0.2, 0.2], [0.6, 0.3, 0.15]], opacity: 0.7}
        - {kind: noise, scale: 0.3, amplitude: 0.35, octaves: 4}
        - {kind: spots, density: 30, radius: [0.02, 0.06], palette: [[0.3, 0.28, 0.25], [0.9, 0.88, 0.8]]}

  - name: pipe
    type: cylinder
    base: [0.0, 0.0, 0.0]
    axis: [0, 0, 1]
    radius: 0.2
    height: 5.0
    caps: true
    texels_per_metre: 250
    texture:
      base: [0.8, 0.55, 0.15]
      layers:
        - {kind: gradient, axis: u, colours: [[0.9, 0.6, 0.1], [0.9, 0.85, 0.3], [0.5, 0.6, 0.3], [0.85, 0.35, 0.15], [0.9, 0.6, 0.1]], opacity: 0.7}
        - {kind: stripes, axis: u, period: 0.315, width: 0.03, palette: [[0.05, 0.05, 0.05], [0.95, 0.95, 0.95], [0.1, 0.2, 0.7]]}
        - {kind: stripes, axis: v, period: 0.5, width: 0.06, palette: [[0.95, 0.95, 0.95], [0.1, 0.1, 0.1], [0.1, 0.3, 0.8], [0.8, 0.1, 0.1]]}
        - {kind: blobs, count: 40, radius: [0.04, 0.15], palette: [[0.2, 0.4, 0.12], [0.35, 0.3, 0.15], [0.55, 0.6, 0.3]], roughness: 0.6, opacity: 0.9}
        - {kind: noise, scale: 0.06, amplitude: 0.3, octaves: 3}
  - {name: flange_1, type: cylinder, base: [0, 0, 0.98], radius: 0.27, height: 0.05, texture: &steel {base: [0.35, 0.35, 0.38], layers: [{kind: noise, scale: 0.03, amplitude: 0.4}, {kind: blobs, count: 4, radius: [0.02, 0.06], palette: [[0.3, 0.45, 0.15]]}]}}
  - {name: flange_2, type: cylinder, base: [0, 0, 1.98], radius: 0.27, height: 0.05, texture: *steel}
  - {name: flange_3, type: cylinder, base: [0, 0, 2.98], radius: 0.27, height: 0.05, texture: *steel}
  - {name: clamp_1, type: cylinder, base: [0, 0, 0.5], radius: 0.215, height: 0.04, texture: &clamp {base: [0.75, 0.75, 0.72], layers: [{kind: noise, scale: 0.02, amplitude: 0.3}]}}
  - {name: clamp_2, type: cylinder, base: [0, 0, 1.5], radius: 0.215, height: 0.04, texture: *clamp}
  - {name: clamp_3, type: cylinder, base: [0, 0, 2.5], radius: 0.215, height: 0.04, texture: *clamp}
  - {name: bolt_1, type: box, centre: [0.24, 0.0, 0.52], size: [0.06, 0.08, 0.07], texture: &bolt {base: [0.6, 0.6, 0.55], layers: [{kind: noise, scale: 0.01, amplitude: 0.3}]}}
  - {name: bolt_2, type: box, centre: [-0.12, 0.208, 1.52], size: [0.06, 0.08, 0.07], yaw_deg: 120, texture: *bolt}
  - {name: bolt_3, type: box, centre: [-0.12, -0.208, 2.52], size: [0.06, 0.08, 0.07], yaw_deg: 240, texture: *bolt}
  - {name: anode_1, type: box, centre: [0.0, -0.25, 0.8], size: [0.12, 0.1, 0.3], texture: &anode {base: [0.8, 0.8, 0.85], layers: [{kind: noise, scale: 0.02, amplitude: 0.5}]}}
  - {name: anode_2, type: box, centre: [0.177, 0.177, 1.8], size: [0.1, 0.12, 0.3], yaw_deg: 45, texture: *anode}
  - {name: anode_3, type: box, centre: [-0.25, 0.0, 2.2], size: [0.1, 0.12, 0.3], texture: *anode}

  # Seabed structures around the pipe: what the camera sees behind it at each azimuth.
  - name: pile
    type: cylinder
    base: [3.5, -2.5, 0.0]
    radius: 0.35
    height: 6.0
    texture:
      base: [0.55, 0.55, 0.6]
      layers:
        - {kind: stripes, axis: v, period: 0.8, width: 0.2, palette: [[0.9, 0.85, 0.1], [0.1, 0.1, 0.1]]}
        - {kind: blobs, count: 30, radius: [0.1, 0.3], palette: [[0.25, 0.4, 0.15]], opacity: 0.8}
  - name: pipeline
    type: cylinder
    base: [-6.0, 5.5, 0.25]
    axis: [1.0, -0.35, 0.0]
    radius: 0.25
    height: 12.0
    texture:
      base: [0.2, 0.22, 0.25]
      layers:
        - {kind: stripes, axis: v, period: 1.5, width: 0.12, colour: [0.95, 0.95, 0.9]}
        - {kind: blobs, count: 60, radius: [0.1, 0.4], palette: [[0.3, 0.45, 0.15], [0.5, 0.45, 0.3]], opacity: 0.8}
  - name: mattress
    type: box
    centre: [-3.0, -2.0, 0.15]
    size: [2.0, 1.2, 0.3]
    yaw_deg: 25
    texture:
      base: [0.7, 0.68, 0.62]
      layers:
        - {kind: mosaic, tile: [0.3, 0.3], palette: [[0.75, 0.73, 0.68], [0.55, 0.53, 0.5]], grout: 0.03, grout_colour: [0.2, 0.2, 0.2]}
        - {kind: noise, scale: 0.1, amplitude: 0.3}
  - name: frame
    type: box
    centre: [2.8, 2.6, 0.6]
    size: [1.2, 0.8, 1.2]
    yaw_deg: -30
    texture:
      base: [0.85, 0.45, 0.1]
      layers:
        - {kind: stripes, axis: u, period: 0.3, width: 0.1, colour: [0.1, 0.1, 0.1]}
        - {kind: noise, scale: 0.1, amplitude: 0.3}
  - {name: boulder_1, type: ellipsoid, centre: [-2.2, 1.4, 0.0], radii: [0.5, 0.4, 0.35], yaw_deg: 10, texture: &rock {base: [0.42, 0.4, 0.36], layers: [{kind: noise, scale: 0.08, amplitude: 0.5, octaves: 3}, {kind: blobs, count: 8, radius: [0.05, 0.15], palette: [[0.3, 0.45, 0.2], [0.6, 0.55, 0.45]], opacity: 0.8}]}}
  - {name: boulder_2, type: ellipsoid, centre: [1.5, -3.4, 0.0], radii: [0.7, 0.5, 0.45], yaw_deg: 70, texture: *rock}
  - {name: boulder_3, type: ellipsoid, centre: [-1.2, -3.0, 0.0], radii: [0.4, 0.35, 0.3], texture: *rock}
  - {name: boulder_4, type: ellipsoid, centre: [3.6, 0.6, 0.0], radii: [0.45, 0.6, 0.4], yaw_deg: -20, texture: *rock}
  - {name: boulder_5, type: ellipsoid, centre: [-3.6, -0.4, 0.0], radii: [0.6, 0.45, 0.5], yaw_deg: 45, texture: *rock}
  - {name: block_1, type: box, centre: [1.6, 0.9, 0.1], size: [0.4, 0.3, 0.2], yaw_deg: 15, texture: &concrete {base: [0.65, 0.63, 0.6], layers: [{kind: noise, scale: 0.05, amplitude: 0.4}]}}
  - {name: block_2, type: box, centre: [-0.5, -0.95, 0.1], size: [0.3, 0.4, 0.2], yaw_deg: -25, texture: *concrete}

  # Marker plates on the seabed around the pipe foot (fine texels for crisp markers).
  - {name: plate_e, type: rect, origin: [0.45, -0.15, 0.004], u: [0.3, 0, 0], v: [0, 0.3, 0], texels_per_metre: 500, texture: &plate {base: [0.8, 0.8, 0.78], layers: [{kind: noise, scale: 0.05, amplitude: 0.1}]}}
  - {name: plate_n, type: rect, origin: [-0.15, 0.45, 0.004], u: [0.3, 0, 0], v: [0, 0.3, 0], texels_per_metre: 500, texture: *plate}
  - {name: plate_w, type: rect, origin: [-0.75, -0.15, 0.004], u: [0.3, 0, 0], v: [0, 0.3, 0], texels_per_metre: 500, texture: *plate}
  - {name: plate_s, type: rect, origin: [-0.15, -0.75, 0.004], u: [0.3, 0, 0], v: [0, 0.3, 0], texels_per_metre: 500, texture: *plate}

# ArUco DICT_4X4_50 markers on the plates (u along +x, v along +y; read from above).
markers:
  - {id: 10, surface: plate_e, centre: [0.15, 0.15], size: 0.2}
  - {id: 11, surface: plate_n, centre: [0.15, 0.15], size: 0.2}
  - {id: 12, surface: plate_w, centre: [0.15, 0.15], size: 0.2}
  - {id: 13, surface: plate_s, centre: [0.15, 0.15], size: 0.2}
