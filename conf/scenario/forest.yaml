# One robot from a start to a goal through a cluttered field of spheres (the foundation's job):
# three staggered rows, 0.5 m between sphere surfaces, two spheres almost on the straight line.
name: forest
starts: [[0.0, 0.0]]
goals: [[0.2, 4.0]]
obstacles:
  centers: [[-0.9, 1.0], [0.1, 1.0], [1.1, 1.0],
            [-0.45, 2.0], [0.55, 2.0],
            [-0.78, 3.0], [0.22, 3.0], [1.22, 3.0]]
  radii: 0.25
region:
  lower: [-.inf, 0.75, -.inf]
  upper: [.inf, 3.25, .inf]
