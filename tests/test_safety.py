"""The predictive safety filter (rl_env.safety): unsafe residuals are replaced (checked against the
simulator), safe ones pass unchanged, the fallback and the compute budget work, the controllers are untouched."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from controllers import make_controller
from envs.car import CarState
from envs.sim import SimCar, SimEffects, VehicleParams
from rl_env.safety import FALLBACK_MIN_SPEED, FALLBACK_SPEED, SafetyFilter, clearance

VEHICLE = VehicleParams()
TICK = 0.025  # the base controller's period, as in the RL env
# On the C-track at s = 1.5 m the raceline heads for the right wall (the outside of the left-hand corner at
# s ~ 10 m) and runs ~0.3 m from it 2-5 m further on (asserted below): steering right leaves the track there.
APPROACH_S = 1.5


@pytest.fixture(scope="module")
def base(c_track):
    return make_controller({"name": "map"}, c_track, VEHICLE, "turbo")


@pytest.fixture(scope="module")
def sf(c_track, turbo, base):
    """A filter with a generous budget, so that a loaded test machine does not time it out."""
    return SafetyFilter(c_track, VEHICLE, turbo, base, base, budget_s=1.0)


def placed(track, tires, s: float, d: float = 0.0, dyaw: float = 0.0, speed: float | None = None,
           effects: SimEffects = SimEffects()) -> SimCar:
    """A simulated car at raceline position s, offset d to the left, turned by dyaw, at the planned speed."""
    x, y, yaw, _ = track.raceline.curve.at(s)
    nx, ny = -math.sin(yaw), math.cos(yaw)
    car = SimCar(track, VEHICLE, tires, effects, lidar=None, seed=3)
    car.place((x + d * nx, y + d * ny, yaw + dyaw), track.raceline.speed(s) if speed is None else speed)
    return car


def drive(car: SimCar, base, residual: tuple[float, float], ticks: int,
          observe=lambda car: car.rear_axle(car.truth())) -> np.ndarray:
    """Drive as the RL env does (base + residual for one 0.1 s RL step, then the base alone): ``observe(car)`` at each
    tick, by default the rear axle (``car.last_command``: the command sent last)."""
    t0, rear = car.now(), []
    for k in range(ticks):
        steer, speed = base(car.state())
        if k < 4:
            steer, speed = steer + residual[0], speed + residual[1]
        car.last_command = min(max(steer, -VEHICLE.max_steer), VEHICLE.max_steer), min(max(speed, 0.0), VEHICLE.v_max)
        car.send(*car.last_command)
        car.advance_to(t0 + (k + 1) * TICK)
        rear.append(observe(car))
    return np.array(rear)


def stays_inside(track, car: SimCar, base, residual: tuple[float, float], seconds: float = 1.5) -> bool:
    """Whether the rear axle stays inside the track, driving as the RL env does."""
    return all(track.contains(x, y) for x, y in drive(car, base, residual, int(round(seconds / TICK))))


def test_a_command_that_leaves_the_track_is_replaced(c_track, turbo, base, sf):
    curve = c_track.raceline.curve
    assert max(curve.at(APPROACH_S + ds)[3] for ds in np.arange(0.0, 10.0, 0.5)) > 0.5  # a left-hand corner ahead
    ahead = slice(int((APPROACH_S + 2.0) / curve.spacing), int((APPROACH_S + 5.0) / curve.spacing))
    assert np.max(clearance(c_track, 0.0)[1][ahead]) > -0.4  # the raceline near the right wall
    proposed = (-0.15, 2.0)  # full steer to the outside, faster
    base.reset()
    d = sf.filter(placed(c_track, turbo, APPROACH_S).state(), proposed)
    assert d.intervened and not d.timed_out
    assert d.residual != proposed and d.change[0] > 0.0
    base.reset()
    assert not stays_inside(c_track, placed(c_track, turbo, APPROACH_S), base, proposed)  # ground truth: unsafe
    base.reset()
    assert stays_inside(c_track, placed(c_track, turbo, APPROACH_S), base, d.residual)


def test_a_safe_command_passes_unchanged(c_track, turbo, base, sf):
    left, right = clearance(c_track, 0.0)
    s = c_track.raceline.curve.s_knots[int(np.argmax(np.minimum(left, -right)))]  # the widest margin on both sides
    for proposed in ((0.0, 0.0), (0.02, 0.3)):
        base.reset()
        d = sf.filter(placed(c_track, turbo, s).state(), proposed)
        assert not d.intervened and not d.fallback and d.command_scale == 1.0
        assert d.residual == proposed and d.change == (0.0, 0.0)


def test_the_fallback_is_used_when_nothing_is_safe(c_track, turbo, base, sf):
    # 0.35 m inside the right wall (the raceline is ~0.35 m from it here), heading 0.6 rad towards it at 6 m/s
    car = placed(c_track, turbo, APPROACH_S, d=-0.1, dyaw=-0.6, speed=6.0)
    base.reset()
    d = sf.filter(car.state(), (0.1, 1.0))
    assert d.fallback and d.intervened and not d.timed_out
    assert d.command_scale is None and d.residual == (0.0, 0.0) and d.command is None
    d = sf.filter(car.state(), (0.0, 0.0))
    assert d.fallback and not d.intervened  # what was proposed is what the fallback does


def fallback_stays_inside(track, car: SimCar, fallback, cap: float, seconds: float = 2.0) -> bool:
    """Ground truth: whether the rear axle stays inside with the fallback controller driving at 40 Hz, capped."""
    fallback.reset()
    t0 = car.now()
    for k in range(int(round(seconds / TICK))):
        steer, speed = fallback(car.state())
        car.send(steer, min(speed, cap))
        car.advance_to(t0 + (k + 1) * TICK)
        if not track.contains(*car.rear_axle(car.truth())):
            return False
    return True


def test_the_e2e_fallback_brakes_hard_where_its_usual_speed_leaves_the_track(c_track, turbo):
    # at s = 35 m, turned 0.7 rad off the raceline at 4 m/s: the fallback at its usual cap (3 m/s) leaves the
    # track, braking to 1 m/s turns the car in time (ground truth in the simulator)
    pp = make_controller({"name": "pp"}, c_track, VEHICLE, "turbo")
    at = dict(s=35.0, dyaw=-0.7, speed=4.0)
    assert not fallback_stays_inside(c_track, placed(c_track, turbo, **at), pp, FALLBACK_SPEED)
    assert fallback_stays_inside(c_track, placed(c_track, turbo, **at), pp, FALLBACK_MIN_SPEED)
    pp.reset()
    d = SafetyFilter(c_track, VEHICLE, turbo, None, pp, budget_s=1.0).filter(placed(c_track, turbo, **at).state(), (0.0, 6.0))
    assert d.fallback and not d.timed_out and d.residual == d.command and 0.0 < d.command[1] <= FALLBACK_MIN_SPEED
    # turned 0.5 rad instead, the usual fallback keeps the margin: it drives at its usual cap
    pp.reset()
    d = SafetyFilter(c_track, VEHICLE, turbo, None, pp, budget_s=1.0).filter(
        placed(c_track, turbo, **{**at, "dyaw": -0.5}).state(), (-0.4, 7.0))
    assert d.fallback and d.command[1] == FALLBACK_SPEED


def max_heading_error(track, car: SimCar, base, residual: tuple[float, float], seconds: float = 1.5) -> float:
    """Ground truth: the largest |heading - raceline heading| (the heading filter's measure) driving as the RL env does."""
    base.reset()
    s_hint = [None]  # the last tick's raceline s: the projection's hint, as the referee's

    def heading_error(c: SimCar) -> float:
        st = c.state()
        s_hint[0], _, dpsi = track.raceline.frenet(st.x, st.y, st.yaw, s_hint[0])
        return abs(dpsi)

    return float(np.max(drive(car, base, residual, int(round(seconds / TICK)), heading_error)))


def test_with_a_heading_limit_a_command_the_heading_filter_would_stop_is_scaled_down(c_track, turbo, base, sf):
    # at s = 36 m, turned 0.3 rad right of the raceline at 3 m/s, steering 0.1 rad further: inside the track, but the
    # heading error grows past the heading filter's pi/6 (ground truth); half of it stays under
    at, proposed, limit = dict(s=36.0, dyaw=-0.3, speed=3.0), (0.1, 0.0), math.pi / 6
    assert stays_inside(c_track, placed(c_track, turbo, **at), base, proposed)
    assert max_heading_error(c_track, placed(c_track, turbo, **at), base, proposed) > limit
    base.reset()
    assert not sf.filter(placed(c_track, turbo, **at).state(), proposed).intervened  # no limit: the track alone
    base.reset()
    d = sf.filter(placed(c_track, turbo, **at).state(), proposed, heading_limit=limit)
    assert d.intervened and d.command_scale is not None and d.command_scale < 1.0
    assert max_heading_error(c_track, placed(c_track, turbo, **at), base, d.residual) < limit


def test_the_time_budget_falls_back_without_failing(c_track, turbo, base):
    st = placed(c_track, turbo, 20.0).state()
    d = SafetyFilter(c_track, VEHICLE, turbo, base, base, budget_s=0.0).filter(st, (0.01, 0.1))
    assert d.timed_out and d.fallback and d.residual == (0.0, 0.0)
    # E2E mode: the fallback controller's command, its speed capped
    pp = make_controller({"name": "pp"}, c_track, VEHICLE, "turbo")
    d = SafetyFilter(c_track, VEHICLE, turbo, None, pp, budget_s=0.0).filter(st, (0.1, 6.0))
    assert d.timed_out and d.fallback and d.command is not None and d.residual == d.command
    assert 0.0 < d.command[1] <= FALLBACK_SPEED
    # ... and never faster than a slow car drives (at least 1 m/s): it brakes, it does not speed a crawling car up
    crawling = placed(c_track, turbo, 20.0, speed=0.8).state()
    d = SafetyFilter(c_track, VEHICLE, turbo, None, pp, budget_s=0.0).filter(crawling, (0.1, 0.8))
    assert d.fallback and 0.0 < d.command[1] <= 1.0


def test_the_counters_count(c_track, turbo, base):
    sf = SafetyFilter(c_track, VEHICLE, turbo, base, base, budget_s=1.0)
    base.reset()
    sf.filter(placed(c_track, turbo, 20.0).state(), (0.0, 0.0))  # safe
    sf.filter(placed(c_track, turbo, APPROACH_S).state(), (-0.15, 2.0))  # replaced
    sf.filter(CarState(0.0, math.nan, 0.0, 0.0, 3.0, 0.0, 0.0), (0.05, 0.5))  # a broken estimate: falls back
    sf.budget_s = 0.0
    sf.filter(placed(c_track, turbo, 20.0).state(), (0.05, 0.5))  # out of time
    assert (sf.steps, sf.interventions, sf.fallbacks, sf.timeouts, sf.errors) == (4, 3, 2, 1, 1)


def test_the_real_controllers_are_untouched(c_track, turbo, base, sf):
    car = placed(c_track, turbo, 5.0)
    base.reset()
    for _ in range(8):  # some driving, so that the Frenet hint and the last steering are set
        base(car.state())
        car.advance_to(car.now() + TICK)
    before = (base._s, base._steer)
    for proposed in ((0.0, 0.0), (-0.15, 2.0), (0.15, -0.5)):
        sf.filter(car.state(), proposed)
    assert (base._s, base._steer) == before
    pp = make_controller({"name": "pp"}, c_track, VEHICLE, "turbo")
    pp(car.state())
    before = (pp._s, pp._steer)
    SafetyFilter(c_track, VEHICLE, turbo, None, pp, budget_s=1.0).filter(car.state(), (0.4, 8.0))
    assert (pp._s, pp._steer) == before


def test_the_prediction_follows_the_simulator(c_track, turbo, base, sf):
    """The rear axle after 0.8 s as predicted and as simulated: same model, same delay, no estimate noise."""
    errors = []
    for s, residual in ((4.0, (0.05, 1.0)), (12.0, (-0.08, -0.5)), (28.0, (0.0, 0.0))):
        car = placed(c_track, turbo, s, effects=SimEffects(0.02, 0.0, 0.0, 0.0, 0.0, 0.0))
        base.reset()
        drive(car, base, (0.0, 0.0), 20)  # settle: the base has been driving, as the prediction assumes
        predicted, safe = sf.predict(car.state(), residual, car.last_command)
        truth = drive(car, base, residual, sf.n_ticks)
        assert safe and len(predicted) == sf.n_ticks
        errors.append(np.hypot(*(predicted[-1] - truth[-1])))
    assert max(errors) < 0.01, errors  # ~1 mm


def test_the_margin_check_is_never_optimistic(c_track, turbo, base):
    margin = 0.1
    sf = SafetyFilter(c_track, VEHICLE, turbo, base, base, margin=margin)
    walls = []
    for poly in (c_track.left, c_track.right):  # boundaries at 2 mm
        a, b = poly, np.roll(poly, -1, axis=0)
        walls.append((a[:, None] + np.linspace(0.0, 1.0, 50, endpoint=False)[None, :, None] * (b - a)[:, None]).reshape(-1, 2))
    tree = cKDTree(np.vstack(walls))
    pts = np.random.default_rng(0).uniform(c_track.left.min(axis=0), c_track.left.max(axis=0), (3000, 2))
    safe = np.array([sf.inside(x, y)[0] for x, y in pts])
    dist = tree.query(pts)[0]
    truly = np.array([c_track.contains(x, y) for x, y in pts]) & (dist >= margin)
    assert not np.any(safe & ~truly)
    assert np.sum(truly & ~safe) < 0.05 * np.sum(truly) and np.all(dist[truly & ~safe] < margin + 0.05)


def test_a_lidar_controller_cannot_be_predicted(c_track, turbo, base):
    ftg = make_controller({"name": "ftg"}, c_track, VEHICLE, "turbo")
    with pytest.raises(ValueError, match="LiDAR"):
        SafetyFilter(c_track, VEHICLE, turbo, ftg, base)


@pytest.fixture(scope="module")
def circuit_450(turbo):
    from envs.world import make_track
    from rl_env.factory import generated_track

    return make_track(generated_track("13:450"), turbo)


# A state of a pretrained policy's zero-shot deployment on that circuit (Turbo, under the filter with hold), at the
# RL step where every scaled proposal failed: 9.9 m/s into a corner, its steering residual holding it off the raceline.
TOP_SPEED = {"state": CarState(18.865, -7.544782557847423, 78.07414633618933, 2.3966514850057856, 9.935445501010605,
                               0.23634651217803831, -0.5298116026693602),
             "proposed": (0.013040361553430557, 1.1223789006471634), "last": (-0.07188571899822617, 10.0),
             "heading_limit": 0.4735987755982988, "base_s": 177.64658054548224, "base_steer": -0.09101827352932358}


def test_a_car_held_off_the_raceline_at_top_speed_brakes_on_its_line(circuit_450, turbo):
    """safety.hold: where every scaled proposal fails (each steps the steering back to the base's after one RL step,
    which at top speed off the raceline asks for more grip than there is), the filter keeps the proposal's steering
    and brakes, predicted over the horizon, instead of the unchecked fallback (docs/generalist.md)."""
    base = make_controller({"name": "map"}, circuit_450, VEHICLE, "turbo")
    c = TOP_SPEED

    def decide(hold: bool):
        sf = SafetyFilter(circuit_450, VEHICLE, turbo, base, base, budget_s=1.0, backup=(0.0, -0.5), hold=hold)
        base._s, base._steer = c["base_s"], c["base_steer"]
        scaled = [sf.predict(c["state"], (k * c["proposed"][0], k * c["proposed"][1]), c["last"],
                             heading_limit=c["heading_limit"])[1] for k in sf.scales]
        return scaled, sf.filter(c["state"], c["proposed"], c["last"], heading_limit=c["heading_limit"])

    scaled, d = decide(hold=True)
    assert not any(scaled)
    assert d.held and not d.fallback and d.intervened
    assert d.residual == (d.command_scale * c["proposed"][0], -0.5)
    _, d = decide(hold=False)
    assert d.fallback and d.residual == (0.0, -0.5)  # without it: the base's steering back in one step



# The RL step after TOP_SPEED, where (under safety.last_resort=longest) no candidate was safe, the fallback included.
SPINNING = {"state": CarState(18.935, -8.030671682661541, 78.53165052998767, 2.3647240276793737, 9.555500998917127,
                              0.2853920253588227, -0.6936177150993632),
            "proposed": (0.0034277161583304403, 1.6816250681877136), "last": (-0.096667, 8.817226676993194),
            "heading_limit": 0.4735987755982988, "base_s": 178.35340635391842, "base_steer": -0.096667}


def test_where_nothing_is_safe_the_braking_candidate_kept_longest_beats_the_fallback(circuit_450, turbo):
    """safety.last_resort=longest: where no candidate is safe, the braking candidates (the proposal's steering with the
    backup's speed residual, held) and the fallback are compared, and the one predicted to keep the margin longest
    drives; at this state that is not the fallback, whose one-tick steering step spins the car."""
    base = make_controller({"name": "map"}, circuit_450, VEHICLE, "turbo")
    c = SPINNING
    sf = SafetyFilter(circuit_450, VEHICLE, turbo, base, base, budget_s=1.0, backup=(0.0, -0.5), last_resort="longest")
    base._s, base._steer = c["base_s"], c["base_steer"]

    def kept(r, held: bool) -> tuple[int, bool]:
        rear, safe = sf.predict(c["state"], r, c["last"], heading_limit=c["heading_limit"], backup=r if held else None)
        return len(rear), safe

    scaled = [kept((k * c["proposed"][0], k * c["proposed"][1]), False) for k in sf.scales]
    braking = {k: kept((k * c["proposed"][0], -0.5), True) for k in sf.scales if k > 0}
    fallback = kept((0.0, -0.5), False)
    assert not any(safe for _, safe in scaled + list(braking.values()) + [fallback])
    d = sf.filter(c["state"], c["proposed"], c["last"], heading_limit=c["heading_limit"])
    assert d.fallback and d.longest and d.held and d.label == f"longest_held_{d.command_scale:g}"
    assert d.residual == (d.command_scale * c["proposed"][0], -0.5)
    assert braking[d.command_scale][0] == max(n for n, _ in braking.values()) > fallback[0]
    d = SafetyFilter(circuit_450, VEHICLE, turbo, base, base, budget_s=1.0, backup=(0.0, -0.5)).filter(
        c["state"], c["proposed"], c["last"], heading_limit=c["heading_limit"])
    assert d.fallback and not d.longest and d.residual == (0.0, -0.5)  # the default: the fallback, unchecked
    with pytest.raises(ValueError, match="last_resort"):
        SafetyFilter(circuit_450, VEHICLE, turbo, base, base, last_resort="best")


def test_the_budget_running_out_while_comparing_the_last_resorts_is_a_timeout(circuit_450, turbo):
    """last_resort=longest's extra rollouts count against the budget: past it the fallback drives, counted as a timeout."""
    base = make_controller({"name": "map"}, circuit_450, VEHICLE, "turbo")
    c, calls = SPINNING, iter(range(1000))
    # one clock reading for the deadline and one before each rollout: the four scaled candidates and the first
    # braking one fit in the budget, the second braking one does not
    sf = SafetyFilter(circuit_450, VEHICLE, turbo, base, base, budget_s=5.5, backup=(0.0, -0.5), last_resort="longest",
                      clock=lambda: float(next(calls)))
    base._s, base._steer = c["base_s"], c["base_steer"]
    d = sf.filter(c["state"], c["proposed"], c["last"], heading_limit=c["heading_limit"])
    assert d.timed_out and d.fallback and not d.longest and d.residual == (0.0, -0.5) and d.label == "timeout"
    assert sf.timeouts == 1
