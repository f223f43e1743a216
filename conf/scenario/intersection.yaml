# The intersection game (reference-code.md s6): two 0.5 m wide corridors crossing at the origin.
name: intersection
paper_labels: [R2, R1]
starts: [[0.0, -1.0], [-1.0, 0.0]]
goals: [[0.0, 1.0], [1.0, 0.0]]
obstacles:
  centers: [[0.5, 1.0], [-0.5, 1.0], [0.5, -1.0], [-0.5, -1.0],
            [0.5, 0.5], [-0.5, 0.5], [0.5, -0.5], [-0.5, -0.5],
            [1.0, 0.5], [-1.0, 0.5], [1.0, -0.5], [-1.0, -0.5]]
  radii: 0.25
region:             # the central square |x|, |y| <= 0.25
  lower: [-0.25, -0.25, -.inf]
  upper: [0.25, 0.25, .inf]
