# The 1.6 x 1 x 1 m test tank of Peng et al. (2024), filled to 0.92 m.
# Primitives, texture layers and markers: see uwpose/synth/scene.py and textures.py.
# Textures are painted from the generation seed; colours are linear albedos in 0..1.
#
# Learnability comes first: every wall has its own colour family, a random tile
# mosaic (a unique local pattern everywhere), large shapes and a slow colour ramp
# (position cues that survive blur and turbidity), so a view identifies where the
# camera is. Fittings (pipes, a filter box, a block, a rock) give parallax.
name: tank
world_frame_name: tank        # frame_id of the tracker's PoseStamped messages
world_frame: >-
  tank: right-handed, z up, origin at the centre of the tank floor, x along the
  1.6 m side, y along the 1 m side (m)
texels_per_metre: 400

lighting:
  ambient:                    # the lab's ceiling lights through the water surface
    colour: [1.0, 0.96, 0.88]
    irradiance: 1.0
    from_above: 0.6
    surface_z: 0.92
    veil_gain: 0.35
  caustics: {strength: 0.0, period_m: 0.25, speed_mps: 0.04}   # --caustics S turns them on
  emission_colour: [0.9, 0.95, 1.0]

objects:
  - name: tank
    type: room
    min: [-0.8, -0.5, 0.0]
    max: [0.8, 0.5, 0.92]
    faces:
      floor:
        caustics: true
        texture:
          base: [0.62, 0.62, 0.60]
          layers:
            - {kind: gradient, axis: u, colours: [[0.75, 0.55, 0.35], [0.55, 0.65, 0.55], [0.35, 0.5, 0.75]], opacity: 0.5}
            - kind: mosaic
              tile: [0.08, 0.08]
              palette: [[0.85, 0.85, 0.82], [0.55, 0.55, 0.55], [0.3, 0.3, 0.32], [0.75, 0.62, 0.4], [0.4, 0.55, 0.7]]
              jitter: 0.15
              opacity: 0.55
              grout: 0.006
              grout_colour: [0.12, 0.12, 0.12]
            - {kind: shapes, count: 10, size: [0.12, 0.28], palette: [[0.9, 0.2, 0.1], [0.1, 0.2, 0.8], [0.95, 0.8, 0.1], [0.1, 0.6, 0.2], [0.05, 0.05, 0.05]], opacity: 0.85}
            - {kind: noise, scale: 0.04, amplitude: 0.25, octaves: 3}
            - {kind: spots, density: 120, radius: [0.003, 0.009], palette: [[0.2, 0.18, 0.15], [0.8, 0.78, 0.7]]}
      wall_xpos:
        texture:
          base: [0.55, 0.7, 0.85]
          layers:
            - {kind: gradient, axis: u, colours: [[0.35, 0.55, 0.9], [0.85, 0.9, 0.95], [0.25, 0.75, 0.8]], opacity: 0.6}
            - kind: mosaic
              tile: [0.1, 0.1]
              palette: [[0.9, 0.92, 0.95], [0.2, 0.35, 0.7], [0.55, 0.75, 0.9], [0.95, 0.85, 0.3], [0.15, 0.15, 0.2]]
              jitter: 0.12
              opacity: 0.6
              grout: 0.008
              grout_colour: [0.1, 0.12, 0.15]
            - {kind: shapes, count: 6, size: [0.15, 0.3], palette: [[0.9, 0.15, 0.1], [0.05, 0.05, 0.05], [0.95, 0.95, 0.9], [0.9, 0.6, 0.05]], opacity: 0.9}
            - {kind: stripes, axis: v, period: 0.46, width: 0.025, colour: [0.05, 0.1, 0.3], random_phase: false}
            - {kind: noise, scale: 0.05, amplitude: 0.2}
      wall_xneg:
        texture:
          base: [0.85, 0.7, 0.5]
          layers:
            - {kind: gradient, axis: u, colours: [[0.9, 0.55, 0.3], [0.95, 0.85, 0.6], [0.7, 0.4, 0.3]], opacity: 0.6}
            - kind: mosaic
              tile: [0.1, 0.1]
              palette: [[0.95, 0.9, 0.8], [0.8, 0.45, 0.2], [0.55, 0.3, 0.2], [0.95, 0.75, 0.35], [0.2, 0.15, 0.1]]
              jitter: 0.12
              opacity: 0.6
              grout: 0.008
              grout_colour: [0.15, 0.1, 0.08]
            - {kind: shapes, count: 6, size: [0.15, 0.3], palette: [[0.1, 0.3, 0.8], [0.05, 0.05, 0.05], [0.1, 0.6, 0.25], [0.95, 0.95, 0.9]], opacity: 0.9}
            - {kind: noise, scale: 0.05, amplitude: 0.2}
      wall_ypos:
        texture:
          base: [0.55, 0.8, 0.55]
          layers:
            - {kind: gradient, axis: u, colours: [[0.3, 0.7, 0.3], [0.8, 0.9, 0.6], [0.2, 0.55, 0.45], [0.7, 0.85, 0.3]], opacity: 0.6}
            - kind: mosaic
              tile: [0.1, 0.1]
              palette: [[0.9, 0.95, 0.88], [0.25, 0.6, 0.25], [0.6, 0.8, 0.4], [0.1, 0.3, 0.15], [0.95, 0.9, 0.4]]
              jitter: 0.12
              opacity: 0.6
              grout: 0.008
              grout_colour: [0.08, 0.15, 0.08]
            - {kind: shapes, count: 9, size: [0.15, 0.3], palette: [[0.85, 0.1, 0.5], [0.05, 0.05, 0.05], [0.95, 0.95, 0.9], [0.2, 0.2, 0.8]], opacity: 0.9}
            - {kind: noise, scale: 0.05, amplitude: 0.2}
      wall_yneg:
        texture:
          base: [0.8, 0.6, 0.75]
          layers:
            - {kind: gradient, axis: u, colours: [[0.85, 0.45, 0.65], [0.95, 0.85, 0.9], [0.55, 0.35, 0.75], [0.9, 0.5, 0.5]], opacity: 0.6}
            - kind: mosaic
              tile: [0.1, 0.1]
              palette: [[0.95, 0.9, 0.95], [0.7, 0.3, 0.6], [0.9, 0.65, 0.8], [0.35, 0.15, 0.4], [0.95, 0.6, 0.5]]
              jitter: 0.12
              opacity: 0.6
              grout: 0.008
              grout_colour: [0.15, 0.08, 0.15]
            - {kind: shapes, count: 9, size: [0.15, 0.3], palette: [[0.1, 0.5, 0.2], [0.05, 0.05, 0.05], [0.95, 0.95, 0.9], [0.95, 0.8, 0.1]], opacity: 0.9}
            - {kind: noise, scale: 0.05, amplitude: 0.2}
      ceiling:                # the water surface seen from below: lit from above
        emission: 0.55
        texels_per_metre: 100
        texture:
          base: [0.25, 0.3, 0.35]
          layers:
            - {kind: noise, scale: 0.15, amplitude: 0.6, octaves: 2}
            - {kind: blobs, count: 6, radius: [0.08, 0.15], palette: [[0.9, 0.9, 0.85]], roughness: 0.2, opacity: 0.8}

  - name: inlet_pipe          # vertical PVC pipe in the +x +y corner
    type: cylinder
    base: [0.72, 0.42, 0.0]
    axis: [0, 0, 1]
    radius: 0.032
    height: 0.92
    caps: false
    texture:
      base: [0.85, 0.85, 0.82]
      layers:
        - {kind: stripes, axis: v, period: 0.15, width: 0.05, palette: [[0.9, 0.1, 0.1], [0.1, 0.1, 0.1], [0.95, 0.8, 0.1]]}
  - name: outlet_pipe         # horizontal pipe along the +y wall
    type: cylinder
    base: [-0.75, 0.44, 0.18]
    axis: [1, 0, 0]
    radius: 0.028
    height: 1.45
    texture:
      base: [0.3, 0.3, 0.32]
      layers:
        - {kind: stripes, axis: v, period: 0.2, width: 0.04, palette: [[0.95, 0.95, 0.95], [0.9, 0.5, 0.1], [0.2, 0.5, 0.9]]}
  - name: filter_box
    type: box
    centre: [0.52, -0.28, 0.07]
    size: [0.22, 0.15, 0.14]
    yaw_deg: 20
    texture:
      base: [0.15, 0.17, 0.2]
      layers:
        - {kind: stripes, axis: v, period: 0.04, width: 0.012, colour: [0.9, 0.75, 0.1]}
        - {kind: noise, scale: 0.03, amplitude: 0.2}
  - name: block               # a concrete block on the floor
    type: box
    centre: [0.45, 0.22, 0.075]
    size: [0.2, 0.1, 0.15]
    yaw_deg: -10
    texture:
      base: [0.6, 0.58, 0.55]
      layers:
        - {kind: noise, scale: 0.02, amplitude: 0.4, octaves: 3}
        - {kind: spots, density: 800, radius: [0.002, 0.005], palette: [[0.3, 0.3, 0.3], [0.85, 0.85, 0.8]]}
  - name: rock
    type: ellipsoid
    centre: [-0.45, 0.2, 0.0]
    radii: [0.13, 0.1, 0.08]
    yaw_deg: 30
    texture:
      base: [0.45, 0.4, 0.33]
      layers:
        - {kind: noise, scale: 0.03, amplitude: 0.5, octaves: 3}
        - {kind: blobs, count: 6, radius: [0.02, 0.05], palette: [[0.3, 0.45, 0.2]], opacity: 0.7}
  - name: ladder_rail         # a rail down the -x wall
    type: cylinder
    base: [-0.77, -0.25, 0.0]
    axis: [0, 0, 1]
    radius: 0.015
    height: 0.92
    caps: false
    texture:
      base: [0.8, 0.8, 0.82]
      layers:
        - {kind: noise, scale: 0.05, amplitude: 0.2}

# ArUco DICT_4X4_50 markers (cv2.aruco can detect them); centre = [u, v] on the
# surface in metres (u reads right, v up, seen from inside the tank).
markers:
  - {id: 0, surface: tank.wall_xpos, centre: [0.22, 0.45], size: 0.12}
  - {id: 1, surface: tank.wall_xpos, centre: [0.72, 0.28], size: 0.12}
  - {id: 2, surface: tank.wall_xpos, centre: [0.55, 0.7], size: 0.10}
  - {id: 3, surface: tank.wall_ypos, centre: [0.5, 0.5], size: 0.12}
  - {id: 4, surface: tank.wall_ypos, centre: [1.2, 0.35], size: 0.12}
  - {id: 5, surface: tank.wall_yneg, centre: [0.45, 0.55], size: 0.12}
  - {id: 6, surface: tank.wall_yneg, centre: [1.15, 0.3], size: 0.12}
  - {id: 7, surface: tank.wall_xneg, centre: [0.5, 0.5], size: 0.12}
  - {id: 8, surface: tank.floor, centre: [1.15, 0.55], size: 0.12}
  - {id: 9, surface: tank.floor, centre: [1.05, 0.35], size: 0.10}
