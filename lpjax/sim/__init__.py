"""The simulator: its static config and dynamic parameter trees, one run's rollout (the control
step's named stages and the loop driver), the metrics accumulated inside it, the gradient mode's
relaxations, and the builder from a composed config to those trees.
"""
