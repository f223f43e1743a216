"""LoL: LivePoint without the liveness step (the paper's ablation) -- the same nominal force and
point-cloud CBF-QP, every reference speed unscaled."""

from __future__ import annotations

import dataclasses

from lpjax.controllers import livepoint

CONTROLLER = dataclasses.replace(livepoint.CONTROLLER, name="lol", joint=livepoint.joint_without_liveness,
                                 substep_filter=None, liveness_step="removed", doc="LivePoint without liveness (LoL)")
