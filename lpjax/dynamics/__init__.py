"""The plant and its low-level control: SO(3) helpers, the quadrotor rigid body and its RK4
integrator, the LQR nominal force and the geometric force tracking (pure JAX functions).
"""
