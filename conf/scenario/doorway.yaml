# The doorway game (reference-code.md s6): two robots through a 0.30 m gap in a wall of spheres.
name: doorway
paper_labels: [R2, R1]   # robot 0 (perturbed by the released code) is the paper's R2
starts: [[0.25, 0.0], [0.75, 0.0]]
goals: [[0.5, 3.0], [0.5, 3.0]]
obstacles:
  centers: [[-0.9, 2.0], [-0.4, 2.0], [0.1, 2.0], [0.9, 2.0], [1.4, 2.0], [1.9, 2.0]]
  radii: 0.25
region:             # the wall band |y - 2| <= 0.25
  lower: [-.inf, 1.75, -.inf]
  upper: [.inf, 2.25, .inf]
