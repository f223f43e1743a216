"""What a robot sees: point clouds (fixed size + mask), nearest-point searches, the sensor models
(exact sampled spheres, ray-cast lidar, depth camera) and perception, which turns the scene into a
robot's barrier inputs.
"""
