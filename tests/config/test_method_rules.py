"""The rules that involve the control method refuse with the same one-line messages since they ask
the controller (its flags and its ``validate`` hook) instead of naming it: each message below was
recorded from lpjax.config.schema.validate before the move (commit 4e66678)."""

import pytest
from hydra import compose, initialize_config_module

from lpjax.config import schema

#: (overrides, the whole message)
REFUSED = [
    (["controller=orca", "controller.replayed_robot=0"],
     "controller.replayed_robot=0: must be -1 with controller.method=orca (a replay needs method single)"),
    (["controller=single", "controller.replayed_robot=-1"],
     "controller.replayed_robot=-1: must be a robot index in [0, 2) with controller.method=single"),
    (["controller=lol", "controller.liveness=true"],
     "controller.liveness=true: must be false with controller.method=lol (only livepoint has a liveness "
     "step)"),
    (["controller=orca", "controller.liveness=true"],
     "controller.liveness=true: must be false with controller.method=orca (only livepoint has a liveness "
     "step)"),
    (["scenario=window_3d", "fidelity.planar_clamp=false", "controller=orca"],
     "controller.method='orca': must be one of [livepoint, lol, single] with scenario=window_3d (its "
     "scenario.starts leave the plane z = 0; orca plans in that plane)"),
    (["scenario=window_3d", "fidelity.planar_clamp=false", "controller=mpnet"],
     "controller.method='mpnet': must be one of [livepoint, lol, single] with scenario=window_3d (its "
     "scenario.starts leave the plane z = 0; mpnet plans in that plane)"),
    (["controller=mpc_cbf", "liveness.hold=angle"],
     "liveness.hold='angle': must be none with controller.method=mpc_cbf (only livepoint's liveness step "
     "holds a yield)"),
    (["controller=livepoint", "controller.liveness=false", "liveness.hold=passed"],
     "liveness.hold='passed': must be none with controller.liveness=false (only livepoint's liveness step "
     "holds a yield)"),
    (["controller=orca", "liveness.rule=set"],
     "liveness.rule='set': must be pairwise with controller.method=orca (only livepoint has a liveness "
     "step)"),
    (["controller=livepoint", "controller.liveness=false", "liveness.rule=set"],
     "liveness.rule='set': must be pairwise with controller.liveness=false (only livepoint has a liveness "
     "step)"),
    (["controller=mpnet", "sensor=lidar"],
     "sensor.model='lidar': must be exact with controller.method=mpnet (it plans from the true obstacles, "
     "not a point cloud; a ray sensor feeds the point-cloud CBF controllers: livepoint, lol, single)"),
    (["controller=mpc_cbf", "sensor=depth_camera"],
     "sensor.model='depth_camera': must be exact with controller.method=mpc_cbf (it plans from the true "
     "obstacles, not a point cloud; a ray sensor feeds the point-cloud CBF controllers: livepoint, lol, "
     "single)"),
    (["controller=single", "controller.replayed_robot=2"],
     "controller.replayed_robot=2: must be -1 or a robot index in [0, 2) (scenario.starts)"),
    (["controller=single", "scenario=forest"],
     "controller.replayed_robot=0: must be -1 with one robot (a replay needs another robot to control)"),
]


@pytest.mark.parametrize("overrides,message", REFUSED, ids=[" ".join(o) for o, _ in REFUSED])
def test_method_rule_message_is_unchanged(overrides, message):
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=overrides)
    with pytest.raises(schema.ConfigError) as refused:
        schema.validate(cfg)
    assert str(refused.value) == message


@pytest.mark.parametrize("method", ["livepoint", "lol", "single", "orca", "mpc_cbf", "mpnet"])
def test_every_packaged_method_passes_with_its_own_yaml(method):
    with initialize_config_module("lpjax.conf", version_base=None):
        schema.validate(compose("config", overrides=[f"controller={method}", "scenario=intersection"]))
