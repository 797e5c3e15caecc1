# Defaults of the scene files (not a scene: names starting with _ are not listed). Each
# object of a scene file is merged over the entry of its type here, each texture over
# `texture` and each texture layer over the entry of its kind; keys a file or this one
# leaves out that may be null (texture, texels_per_metre, a layer's colour...) are null.
# Reference: uwpose/synth/scene.py (objects) and textures.py (layers).
objects:
  room:                       # faces: the texture, emission, caustics, texels_per_metre of each
    faces: {wall_xneg: &face {emission: 0.0, caustics: false}, wall_xpos: *face, wall_yneg: *face,
            wall_ypos: *face, floor: *face, ceiling: *face}
  box:
    yaw_deg: 0.0
    faces: {xneg: *face, xpos: *face, yneg: *face, ypos: *face, zneg: *face, zpos: *face}
  rect: {emission: 0.0, caustics: false}
  cylinder: {axis: [0, 0, 1], caps: true, faces: {}}   # faces: side and caps textures
  ellipsoid: {yaw_deg: 0.0, caustics: false}
  mesh: {position: [0.0, 0.0, 0.0], rotation_deg: [0.0, 0.0, 0.0], scale: 1.0, caustics: false}
texture: {base: [0.5, 0.5, 0.5], layers: []}
layers:
  solid: {}
  gradient: {axis: u, opacity: 1.0}
  mosaic: {tile: [0.1, 0.1], stagger: 0.0, jitter: 0.0, opacity: 1.0, grout: 0.0,
           grout_colour: [0.1, 0.1, 0.1]}
  noise: {scale: 0.05, octaves: 3, amplitude: 0.15}           # colour null: brightness noise
  blobs: {count: 10, radius: [0.03, 0.1], roughness: 0.35, opacity: 1.0}
  shapes: {count: 4, size: [0.1, 0.25], opacity: 1.0}
  stripes: {axis: v, period: 0.2, warp: 0.0, random_phase: true, opacity: 1.0}
                              # width null: half the period; warp_scale null: three periods
  spots: {density: 50.0, radius: [0.003, 0.01], opacity: 1.0}
