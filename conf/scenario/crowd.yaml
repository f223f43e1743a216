# A crowd swap (beyond the paper: k robots): 8 robots evenly on a circle of radius 2 m, each going to
# the antipodal point, so all of them meet in the middle; no static obstacles (every robot's cloud is
# the other 7 robots' sampled spheres). The constrained region is the central 1 m x 1 m box.
name: crowd
starts: [[2.0, 0.0], [1.41421356, 1.41421356], [0.0, 2.0], [-1.41421356, 1.41421356],
         [-2.0, 0.0], [-1.41421356, -1.41421356], [0.0, -2.0], [1.41421356, -1.41421356]]
goals: [[-2.0, 0.0], [-1.41421356, -1.41421356], [0.0, -2.0], [1.41421356, -1.41421356],
        [2.0, 0.0], [1.41421356, 1.41421356], [0.0, 2.0], [-1.41421356, 1.41421356]]
obstacles:
  centers: []
region:
  lower: [-0.5, -0.5, -.inf]
  upper: [0.5, 0.5, .inf]
