"""The first contact's measurements and the cause rule (lpjax.sim.contact) on constructed steps and runs
with known causes, and on rollouts: the point mass takes the commanded force exactly, the quadrotor does not."""

import jax.numpy as jnp
import numpy as np
import pytest

import lpjax
from lpjax.sim import contact

MASS, GRAVITY, DT = 0.92, 9.81, 0.02
E3 = np.array([0.0, 0.0, 1.0])


def step_of(start, end, v0, v1, force, in_contact, planar=False, divisor=MASS):
    end = np.asarray(end, float)
    distance = np.linalg.norm(end[:, None, :] - end[None, :, :], axis=-1)
    return contact.contact_step(jnp.asarray(start, float), jnp.asarray(end), jnp.asarray(v0, float),
                                jnp.asarray(v1, float), jnp.asarray(force, float), jnp.asarray(in_contact),
                                jnp.asarray(distance), jnp.asarray(divisor), jnp.asarray(MASS), jnp.asarray(GRAVITY),
                                jnp.asarray(DT), planar)


def test_tracking_gap_is_zero_for_the_commanded_force_and_the_difference_per_unit_mass_otherwise():
    force = np.array([[0.3, -0.2, MASS * GRAVITY + 0.1], [0.0, 0.0, MASS * GRAVITY]])
    v0 = np.array([[0.1, 0.2, 0.0], [0.0, 0.0, 0.0]])
    exact = v0 + (force - MASS * GRAVITY * E3) / MASS * DT  # a held force's velocity change
    off = exact + np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.02]])  # robot 1: 0.5 and 1.0 m/s^2 off
    none = np.zeros((2, 2), bool)
    measured = step_of(np.zeros((2, 3)), np.ones((2, 3)), v0, off, force, none)
    np.testing.assert_allclose(np.asarray(measured.tracking_gap), [0.0, np.hypot(0.5, 1.0)], atol=1e-9)
    planar = step_of(np.zeros((2, 3)), np.ones((2, 3)), v0, off, force, none, planar=True)
    np.testing.assert_allclose(np.asarray(planar.tracking_gap), [0.0, 0.5], atol=1e-9)
    # the released plant divides by 1, not by the mass: the same body force reads the same gap
    divided = v0 + (force - MASS * GRAVITY * E3) * DT
    np.testing.assert_allclose(np.asarray(step_of(np.zeros((2, 3)), np.ones((2, 3)), v0, divided, force, none,
                                                  divisor=1.0).tracking_gap), 0.0, atol=1e-9)


def test_partner_and_approaches_of_a_pair_in_contact():
    # robot 0 moves +x by 5 mm, robot 1 (ahead on x) moves -x by 3 mm and sideways by 4 mm; robot 2 is apart
    start = np.array([[0.0, 0.0, 0.0], [0.198, 0.0, 0.0], [5.0, 5.0, 0.0]])
    end = start + np.array([[0.005, 0.0, 0.0], [-0.003, 0.004, 0.0], [0.0, 0.0, 0.0]])
    in_contact = np.zeros((3, 3), bool)
    in_contact[0, 1] = in_contact[1, 0] = True
    measured = step_of(start, end, np.zeros((3, 3)), np.zeros((3, 3)), np.tile(MASS * GRAVITY * E3, (3, 1)),
                       in_contact)
    offset = end[1] - end[0]
    n = offset / np.linalg.norm(offset)
    assert list(np.asarray(measured.partner)) == [1, 0, -1]
    np.testing.assert_allclose(np.asarray(measured.own_approach)[:2],
                               [(end[0] - start[0]) @ n, -((end[1] - start[1]) @ n)], atol=1e-12)
    np.testing.assert_allclose(np.asarray(measured.partner_approach)[:2],
                               [-((end[1] - start[1]) @ n), (end[0] - start[0]) @ n], atol=1e-12)
    assert float(measured.partner_approach[2]) == 0.0 and float(measured.own_approach[2]) == 0.0


def run_record(steps):
    """Feed :func:`contact.update_contact` a constructed run of 2 robots: ``steps`` a list of dicts with
    h (2,), feasible (2,), collided (2,), first (bool), partner (2,), approach (2,), gap (2,), excess (the
    perceived h above h, (2,)), nearest (2, 3)."""
    record = contact.initial_contact(2, jnp.float64)
    for index, s in enumerate(steps):
        measured = contact.ContactStep(jnp.asarray(s.get("gap", [0.0, 0.0])), jnp.asarray(s.get("partner", [-1, -1])),
                                       jnp.asarray(s.get("approach", [0.0, 0.0])), jnp.asarray([0.0, 0.0]))
        h = jnp.asarray(s.get("h", [1.0, 1.0]))
        record = contact.update_contact(record, jnp.asarray(index), measured, h,
                                        jnp.asarray(s.get("feasible", [True, True])), jnp.asarray([True, True]),
                                        jnp.asarray([True, True]), jnp.asarray(s.get("collided", [False, False])),
                                        jnp.asarray(s.get("first", False)), h + jnp.asarray(s.get("excess", 0.0)),
                                        jnp.asarray(s.get("nearest", np.zeros((2, 3)))))
    return record


def cause_of(record):
    return contact.contact_cause(np.asarray(record.robot)[None], np.asarray(record.partner)[None],
                                 np.asarray(record.infeasible_age)[None], np.asarray(record.tracking_gap)[None],
                                 np.asarray(record.partner_approach)[None], np.asarray(record.breach_steps)[None],
                                 np.asarray(record.sensed_excess)[None])[0]


def test_the_record_keeps_the_first_contact_and_counts_back_to_the_infeasible_step_and_the_breach():
    quiet = {}
    steps = [quiet, {"feasible": [False, True]}, quiet, quiet, {"h": [-0.001, 1.0]}, {"h": [0.002, 1.0]},
             {"h": [-0.001, 1.0]}, {"h": [-0.002, 1.0]},
             {"h": [-0.003, 1.0], "collided": [True, True], "first": True, "partner": [1, 0], "gap": [0.7, 0.1],
              "approach": [0.002, 0.004]},
             {"h": [-0.004, -1.0], "collided": [True, True], "partner": [1, 0], "gap": [9.0, 9.0]}]  # not the first
    record = run_record(steps)
    assert int(record.robot) == 0 and int(record.partner) == 1
    assert int(record.infeasible_age) == 7  # step 8 - step 1
    assert int(record.breach_steps) == 3  # steps 6, 7, 8 in a row (the breach at 4 ended at 5)
    assert float(record.tracking_gap) == pytest.approx(0.7) and float(record.partner_approach) == pytest.approx(0.002)
    assert bool(record.feasible)


@pytest.mark.parametrize("case, expected", [
    ({"feasible": [False, True], "at": 0}, "infeasible"),
    ({"feasible": [False, True], "at": 0, "wait": contact.INFEASIBLE_WINDOW + 1, "approach": 0.0}, "sampled_data"),
    ({"approach": contact.APPROACH_MIN, "gap": 9.0}, "neighbour_motion"),
    ({"approach": contact.APPROACH_MIN / 2, "gap": contact.TRACKING_MIN}, "tracking"),
    ({"approach": 0.0, "gap": contact.TRACKING_MIN / 2}, "sampled_data"),
    ({"approach": 0.0, "gap": 0.0, "breach": 2}, "breached"),
    ({"excess": contact.SENSING_MIN, "feasible": [False, True], "at": 0, "approach": 1.0}, "sensing"),
    ({"excess": contact.SENSING_MIN / 2, "approach": 0.0}, "sampled_data"),
    ({"no_contact": True}, "none"),
])
def test_the_rule_names_the_known_cause(case, expected):
    """Constructed runs, each with one cause (or a cause out of reach: infeasible too long ago, a partner
    too slow), through update_contact and the rule, in the rule's order of precedence."""
    steps = [{"feasible": case.get("feasible", [True, True])}]
    steps += [{} for _ in range(case.get("wait", 3))]
    steps += [{"h": [-0.001, 1.0]} for _ in range(case.get("breach", 0) - 1)]
    if not case.get("no_contact"):
        steps.append({"h": [-0.001 if case.get("breach") else 0.001, 1.0], "collided": [True, True], "first": True,
                      "partner": [1, 0], "approach": [case.get("approach", 0.0), 0.0],
                      "gap": [case.get("gap", 0.0), 0.0], "excess": [case.get("excess", 0.0), 0.0]})
    assert cause_of(run_record(steps)) == expected


def test_the_record_counts_back_to_the_nearest_points_last_jump():
    near = np.zeros((2, 3))
    jumped = near + np.array([[contact.SWITCH_MIN * 1.01, 0.0, 0.0], [0.0, 0.0, 0.0]])
    slid = jumped + np.array([[contact.SWITCH_MIN * 0.99, 0.0, 0.0], [0.0, 0.0, 0.0]])  # below the threshold
    steps = [{"nearest": near}, {"nearest": near}, {"nearest": jumped}, {"nearest": slid}, {"nearest": slid},
             {"nearest": slid, "collided": [True, False], "first": True}]
    assert int(run_record(steps).switch_age) == 3  # the jump at step 2, the contact at 5
    assert int(run_record([{"nearest": near}, {"nearest": slid, "collided": [True, False],
                                                 "first": True}]).switch_age) == 0
    assert int(run_record([{"nearest": near, "collided": [True, False], "first": True}]).switch_age) == -1


@pytest.mark.parametrize("negative_before, expected", [(0, "sampled_data"), (1, "breached")])
def test_an_obstacle_contact_is_scored_where_h_is_read(negative_before, expected):
    """A body into the static cloud is scored on the clearance perceived at the step's start, where h
    is read and h < 0 is the contact itself: the sample before is the step before it."""
    steps = [{}] + [{"h": [-0.001, 1.0]} for _ in range(negative_before)]
    steps.append({"h": [-0.002, 1.0], "collided": [True, False], "first": True, "gap": [0.1, 0.0]})
    record = run_record(steps)
    assert int(record.partner) == -1 and int(record.breach_steps) == negative_before + 1
    assert cause_of(record) == expected


@pytest.fixture(scope="module")
def swap_rows():
    """The 4-robot circle swap under LivePoint+, on the quadrotor and on the point mass (2 runs each,
    flying on): both contact (docs/barriers.md)."""
    base = ["scenario=circle_swap", "scenario.count=4", "controller=livepoint_plus", "sim.steps=200",
            "fidelity.stop_at_collision=false"]
    return {model: lpjax.run(base + [f"plant.model={model}"], runs=1, seed=0).runs
            for model in ("quadrotor", "point_mass")}


def test_the_point_mass_takes_the_commanded_force_and_the_quadrotor_does_not(swap_rows):
    point_mass, quadrotor = swap_rows["point_mass"], swap_rows["quadrotor"]
    assert (point_mass.contact_robot >= 0).all() and (quadrotor.contact_robot >= 0).all()
    # exact under a held force (the planar clamp holds z): float32 rounding of dv / dt only, a few ulp of
    # |v| ~ 1 m/s over 0.02 s (6e-8 / 0.02 = 3e-6 m/s^2 each)
    assert point_mass.contact_tracking_gap.max() < 3e-5
    # the attitude loop's lag: tenths of m/s^2 (0.44 and 0.66 measured), four orders above the rounding
    assert quadrotor.contact_tracking_gap.min() > 0.05


def test_the_swap_contacts_are_between_robots_closing_on_each_other(swap_rows):
    for runs in swap_rows.values():
        assert (runs.contact_partner >= 0).all()
        assert (runs.contact_partner_approach > 0).all() and (runs.contact_own_approach > 0).all()
        assert set(runs.contact_cause) <= set(contact.CAUSES)
