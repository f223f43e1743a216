"""What the report says of stopping at the first contact with k > 2 robots (issue 26, item 3): the run
stops, so the per-agent collision rate is about 2/k and the other robots never get to arrive; the
note suggests fidelity.stop_at_collision=false. Frames built by hand: nothing compiles."""

import numpy as np
import pandas as pd
import pytest

from lpjax.config.compose import compose_points, expand_overrides
from lpjax.sweep import report


def _runs(k: int, collided_per_run: int, runs: int = 4) -> pd.DataFrame:
    """``runs`` runs of ``k`` robots that all ended in a robot-robot contact of ``collided_per_run`` robots,
    with one robot arrived before it."""
    frame = {"status": ["collision"] * runs, "nominal": [True] + [False] * (runs - 1), "event_step": [100] * runs,
             "obstacle_collision": [False] * runs, "robot_collision": [True] * runs,
             "min_obstacle_clearance": [np.nan] * runs, "min_robot_distance": [0.15] * runs,
             "h_negative_steps": [3] * runs, "liveness_activations": [0] * runs, "agents": [k] * runs,
             "agents_collided": [collided_per_run] * runs, "agents_arrived": [1] * runs}
    for i in range(k):
        frame[f"arrival_time_{i}"] = [2.0 if i == 0 else np.nan] * runs
    return pd.DataFrame(frame)


def _cfg(*overrides):
    (cfg, _), = compose_points(expand_overrides(list(overrides))[1])
    return cfg


@pytest.mark.parametrize("k", [4, 8])
def test_stopping_at_the_first_contact_is_said_to_make_the_per_agent_rate_2_over_k(k):
    text = " ".join(report.explain(_runs(k, 2), _cfg("scenario=circle_swap", f"scenario.count={k}")))
    assert "stops at its first contact" in text and "never get to arrive" in text
    assert f"2/{k} = {200 / k:.1f} %" in text and f"measured {200 / k:.1f} %" in text
    assert f"{100 / k:.1f} % arrived before the stop" in text
    assert "fidelity.stop_at_collision=false" in text


def test_no_such_note_for_two_robots_or_runs_that_fly_on():
    assert "stops at its first contact" not in " ".join(report.explain(_runs(2, 2), _cfg()))
    flown = " ".join(report.explain(_runs(8, 2), _cfg("scenario=circle_swap", "fidelity.stop_at_collision=false")))
    assert "stops at its first contact" not in flown and "goes on after a contact" in flown
