"""The QPs and the linear algebra under them: the closed-form single-row CBF-QP, the exact
multi-row active-set QP, the batched interior-point QP of MPC-CBF, and small dense solves as
``lax.fori_loop``s.
"""
