"""The first contact of a run, measured where it happens, and the rule that names its cause.

What is measured. Each control step the score stage measures, for every robot, the tracking gap
|F_body - F_cmd| / m [m/s^2] (the mean force the body took over the step, ``acceleration_divisor``
dv/dt + m g e3, against the controller's command, per unit mass; in the plane under
``fidelity.planar_clamp``), and for a
robot in a robot-robot contact its nearest partner, how far the partner moved towards it over the
step and how far it moved towards the partner [m] (:class:`ContactStep`). The metrics carry, per
robot, the last step whose QP had no force meeting its rows and how long its h has been below 0.
At the run's first contact (the first step with a contact while the run was running; the robot of
lowest index among those in it) :func:`update_contact` keeps all of that in :class:`ContactRecord`,
which :mod:`lpjax.sweep.results` writes as the ``contact_*`` columns of runs.parquet.

Also kept, outside the rule: how many steps before the contact the nearest point last jumped by more
than :data:`SWITCH_MIN` (the nearest-point barrier's switch from one obstacle to another).

The rule (:func:`contact_cause`, on those columns; the first that holds names the cause):

1. ``sensing``: the h the controller perceived at the contact step's start exceeded the true scene's
   by at least :data:`SENSING_MIN` -- the sensor (``sensor=lidar|depth_camera``, ``sensor.delay``) did not
   see the body as near as it was (0 for the exact sensor without a delay);
2. ``infeasible``: the robot's QP had no force meeting all its rows at the contact step or within the
   :data:`INFEASIBLE_WINDOW` steps before it -- the constraint could not be held;
3. ``neighbour_motion``: a robot-robot contact in which the partner came towards the robot by at least
   :data:`APPROACH_MIN` over the contact step -- a row that holds the other robot fixed over the step
   (the paper's, ``cbf.neighbor_motion=none``) leaves the partner's share of the closing speed to
   nobody;
4. ``tracking``: the body's mean acceleration over the contact step differed from the command's by at
   least :data:`TRACKING_MIN` (the tracking gap) -- the force the QP chose is not the force the body
   took (the attitude loop's lag);
5. ``sampled_data``: h was >= 0 at the last sample before the contact (the QP feasible, tracking and
   the partner's motion below their thresholds) -- h fell through 0 within the one step between two
   samples, over which the constraint does not hold. A robot-robot contact is scored on the states at
   the step's end, after the h the robot perceived at the step's start: the last sample is that
   (``contact_breach_steps`` 0). A body into the static cloud is scored on the clearance perceived at
   the step's start, the state h is read at (h < 0 there is the contact itself, with delta = the body
   radius): the last sample is the step before (``contact_breach_steps`` <= 1);
6. ``breached``: anything else: h had been below 0 already at the last sample before the contact (for
   ``contact_breach_steps`` steps in a row), with a feasible QP, near-exact tracking and a still partner --
   the barrier's set was left earlier without contact, and the constraint did not bring the robot back
   (e.g. a barrier that reads a breached body as no worse than touching: the sampled surface;
   docs/barriers.md).

Which of these removes the contact is a counterfactual, not this rule: docs/barriers.md, "Why contacts
happen", gives the runs with each cause removed (the point-mass plant, exact neighbour motion, ...).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

#: Control steps before the contact in which an infeasible QP still counts as its cause (0.2 s at 50 Hz).
INFEASIBLE_WINDOW = 10
#: [m] the partner's approach over the contact step that counts (1 mm: 0.05 m/s at 50 Hz).
APPROACH_MIN = 1e-3
#: [m/s^2] the tracking gap that counts (a 2.5 mm position error after 0.1 s).
TRACKING_MIN = 0.5
#: [m^2] the perceived h above the true one that counts (a body 0.5 mm farther at 0.1 m: 2 d dd = 1e-4).
SENSING_MIN = 1e-4
#: [m] a jump of the nearest point between two steps that counts as a switch (a robot at 1 m/s moves 0.02 m).
SWITCH_MIN = 0.05
#: contact_cause's values, in the rule's order, then ``none`` (no contact).
CAUSES = ("sensing", "infeasible", "neighbour_motion", "tracking", "sampled_data", "breached", "none")


class ContactStep(NamedTuple):
    """One control step's contact measurements of one run (all (k,), the score stage's): ``tracking_gap``
    [m/s^2]; ``partner`` int32, the nearest robot in a contact with it (-1: none); ``partner_approach`` and
    ``own_approach`` [m], the partner's and its own move towards the other over the step (0 without a
    partner)."""

    tracking_gap: Array
    partner: Array
    partner_approach: Array
    own_approach: Array


class ContactRecord(NamedTuple):
    """A run's contact diagnostics (:mod:`lpjax.sim.contact`).

    Carried per robot (k,) int32: ``last_infeasible_step`` (-1: never), ``breach_start`` (the first step of
    the current run of steps whose start-of-step h is < 0; -1 while h >= 0), ``last_switch_step`` (-1:
    never); ``previous_nearest`` (k, 3) [m], the nearest point of the step before (nan before the first).
    Kept at the first contact (scalars; -1 or nan before one): ``robot``, ``partner`` (-1: a static obstacle), ``feasible`` (the QP at the contact step),
    ``active`` (a row shaped the force), ``infeasible_age`` (steps since the robot's last infeasible QP;
    -1: never), ``breach_steps`` (control steps in a row, up to and including the contact step, whose
    h (the true scene's, at the step's start) was < 0; 0: h >= 0 when the contact step began),
    ``tracking_gap`` [m/s^2], ``partner_approach``, ``own_approach`` [m], ``switch_age`` (steps since the
    nearest point's last switch; -1: never), ``sensed_excess`` [m^2] (perceived h - true h)."""

    last_infeasible_step: Array
    breach_start: Array
    last_switch_step: Array
    previous_nearest: Array
    robot: Array
    partner: Array
    feasible: Array
    active: Array
    infeasible_age: Array
    breach_steps: Array
    tracking_gap: Array
    partner_approach: Array
    own_approach: Array
    switch_age: Array
    sensed_excess: Array


def initial_contact(num_robots: int, dtype) -> ContactRecord:
    """The record before the first step."""
    never = jnp.full((num_robots,), -1, jnp.int32)
    none_i = jnp.asarray(-1, jnp.int32)
    nan = jnp.asarray(jnp.nan, dtype)
    return ContactRecord(never, never, never, jnp.full((num_robots, 3), jnp.nan, dtype), none_i, none_i,
                         jnp.asarray(False), jnp.asarray(False), none_i, none_i, nan, nan, nan, none_i, nan)


def contact_step(start_position: Array, end_position: Array, start_velocity: Array, end_velocity: Array,
                 force: Array, in_contact: Array, distance: Array, divisor: Array, mass: Array, gravity: Array,
                 control_dt: Array, planar: bool) -> ContactStep:
    """:class:`ContactStep` of one step: positions and velocities (k, 3) at its start and end, the
    commanded ``force`` (k, 3) [N], ``in_contact`` (k, k) bool (pairs in contact), ``distance`` (k, k) [m]
    the centre distances at the step's end (the score stage's, not computed again); the plant's
    ``divisor`` (acceleration_divisor) and ``mass`` [kg], ``gravity`` [m/s^2]; ``planar`` (static): the
    gap in the plane only (the clamp holds z)."""
    e3 = jnp.array([0.0, 0.0, 1.0], force.dtype)
    body_force = divisor * (end_velocity - start_velocity) / control_dt + mass * gravity * e3
    gap = body_force - force
    if planar:
        gap = gap[:, :2]
    tracking_gap = jnp.sqrt(jnp.sum(gap * gap, axis=-1)) / mass
    partner = jnp.argmin(jnp.where(in_contact, distance, jnp.inf), axis=1).astype(jnp.int32)
    has_partner = jnp.any(in_contact, axis=1)
    partner_distance = distance[jnp.arange(distance.shape[0]), partner]
    towards = (end_position[partner] - end_position) / jnp.maximum(
        partner_distance, jnp.finfo(force.dtype).tiny)[:, None]  # unit, from i to its partner
    move = end_position - start_position
    own = jnp.sum(move * towards, axis=-1)
    theirs = -jnp.sum(move[partner] * towards, axis=-1)
    zero = jnp.zeros_like(own)
    return ContactStep(tracking_gap, jnp.where(has_partner, partner, -1), jnp.where(has_partner, theirs, zero),
                       jnp.where(has_partner, own, zero))


def update_contact(record: ContactRecord, step: Array, measured: ContactStep, barrier_value: Array, feasible: Array,
                   active: Array, controlled: Array, collided: Array, first_contact: Array,
                   perceived_value: Array | None = None, nearest_point: Array | None = None) -> ContactRecord:
    """The record after control step ``step``: the robots' (k,) ``barrier_value`` [m^2] (the true scene's),
    QP ``feasible`` and ``active``, who was ``controlled``, who ``collided`` this step (masked by the run
    running); ``first_contact`` () the run's first contact is this step's; ``perceived_value`` (k,) [m^2],
    the h the controller perceived, and ``nearest_point`` (k, 3) [m], its nearest point (None: the true h,
    no switch)."""
    perceived_value = barrier_value if perceived_value is None else perceived_value
    if nearest_point is None:
        nearest_point = jnp.where(jnp.isnan(record.previous_nearest), 0.0, record.previous_nearest)
    jump = jnp.sqrt(jnp.sum((nearest_point - record.previous_nearest) ** 2, axis=-1))
    switched = controlled & (jump > SWITCH_MIN)  # nan before the first step: no switch
    last_switch = jnp.where(switched, step, record.last_switch_step)
    previous_nearest = jnp.where(controlled[:, None], nearest_point, record.previous_nearest)
    last_infeasible = jnp.where(controlled & ~feasible, step, record.last_infeasible_step)
    breached = controlled & (barrier_value < 0)
    breach_start = jnp.where(breached, jnp.where(record.breach_start < 0, step, record.breach_start),
                             jnp.where(controlled, -1, record.breach_start))
    robot = jnp.argmax(collided & controlled).astype(jnp.int32)
    keep = first_contact & jnp.any(collided & controlled)

    def kept(new, old):
        return jnp.where(keep, new, old)

    age = jnp.where(last_infeasible[robot] >= 0, step - last_infeasible[robot], -1)
    switch_age = jnp.where(last_switch[robot] >= 0, step - last_switch[robot], -1)
    breach_steps = jnp.where(breach_start[robot] >= 0, step - breach_start[robot] + 1, 0)
    return ContactRecord(
        last_infeasible, breach_start, last_switch, previous_nearest, kept(robot, record.robot),
        kept(measured.partner[robot], record.partner),
        kept(feasible[robot], record.feasible), kept(active[robot], record.active),
        kept(age.astype(jnp.int32), record.infeasible_age), kept(breach_steps.astype(jnp.int32), record.breach_steps),
        kept(measured.tracking_gap[robot], record.tracking_gap),
        kept(measured.partner_approach[robot], record.partner_approach),
        kept(measured.own_approach[robot], record.own_approach),
        kept(switch_age.astype(jnp.int32), record.switch_age),
        kept((perceived_value[robot] - barrier_value[robot]).astype(record.sensed_excess.dtype), record.sensed_excess))


def contact_cause(robot, partner, infeasible_age, tracking_gap, partner_approach, breach_steps,
                  sensed_excess=None) -> np.ndarray:
    """The module's rule, vectorised over runs (numpy arrays of the ``contact_*`` columns, robot -1: no
    contact; ``sensed_excess`` None: the exact sensor's 0): an object array of :data:`CAUSES`."""
    robot = np.asarray(robot)
    age = np.asarray(infeasible_age)
    with np.errstate(invalid="ignore"):
        sensing = (np.zeros(robot.shape, bool) if sensed_excess is None
                   else np.nan_to_num(np.asarray(sensed_excess, float)) >= SENSING_MIN)
        infeasible = (age >= 0) & (age <= INFEASIBLE_WINDOW)
        moving = (np.asarray(partner) >= 0) & (np.nan_to_num(np.asarray(partner_approach, float)) >= APPROACH_MIN)
        tracking = np.nan_to_num(np.asarray(tracking_gap, float)) >= TRACKING_MIN
    # before the contact: an obstacle contact is scored at the step's start, where h is read (above)
    breach_before = np.asarray(breach_steps) - (np.asarray(partner) < 0)
    cause = np.select([robot < 0, sensing, infeasible, moving, tracking, breach_before <= 0],
                      ["none", "sensing", "infeasible", "neighbour_motion", "tracking", "sampled_data"], "breached")
    return cause.astype(object)
