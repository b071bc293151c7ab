"""The alignment mode (mode 40, docs/alignment.md): bearings from the hydrophones and a camera, outliers, the
plausibility of the new inputs, and closed-loop runs against emulated targets (sim/targets.py) from the plant's true
pose: face the pinger within 3°, approach it at a set depth and stop within 1 m of it; the same with a vision
target."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.align import AlignTracker, vision_angles, yaw_of
from proc_control.config import Behaviour, load_vehicle
from proc_control.limits import DEFAULT_LIMITS, check_ping, check_vision_target, sensor_check
from proc_control.messages import TopicMap, default_types
from proc_control.model.quaternion import quat_from_euler
from sim.runner import ClosedLoop
from sim.scenario import ScenarioError, load_scenario, parse_scenario

CFG = load_vehicle('auv8')
LEVEL = quat_from_euler(0.0, 0.0, 0.0)


def _bearing_error_deg(x: np.ndarray, target: np.ndarray) -> float:
    d = target - x[:3]
    return math.degrees(math.remainder(math.atan2(d[1], d[0]) - yaw_of(x[3:7]), 2 * math.pi))


def test_mode_40_and_the_inputs_are_in_the_tables():
    assert CFG.modes[40].behaviour is Behaviour.ALIGN and load_vehicle('auv7').modes[40].behaviour is Behaviour.ALIGN
    topics = TopicMap.default()
    assert topics['ping'].typename == 'sonia_common/PingAngles' and topics['ping'].max_rate is not None
    vision = topics['vision_target']
    assert vision.typename == 'sonia_common/FilterchainTargetAngle' and vision.in_queue == 10 and vision.max_rate
    assert topics['align_approach'].typename == 'std_msgs/Float32'
    assert default_types().md5sum('sonia_common/FilterchainTargetAngle') == 'edd6e16fb0c8d1d2cae9ac7b01c3cfe0'


def test_plausibility_of_pings_and_vision_targets():
    T = default_types()
    ping = T.new('sonia_common/PingAngles', heading=0.5, elevation=0.3)
    assert check_ping(DEFAULT_LIMITS, ping) is None
    assert 'heading = 180.0' in check_ping(DEFAULT_LIMITS, T.new('sonia_common/PingAngles', heading=180.0))
    assert 'elevation = nan' in check_ping(DEFAULT_LIMITS, T.new('sonia_common/PingAngles', elevation=math.nan))
    ok = T.new('sonia_common/FilterchainTargetAngle', obj_ctr=T.new('geometry_msgs/Pose2D', x=320.0, y=200.0),
               obj_size=40.0)  # fmt: skip
    assert check_vision_target(DEFAULT_LIMITS, ok) is None
    bad = T.new('sonia_common/FilterchainTargetAngle', obj_ctr=T.new('geometry_msgs/Pose2D', x=-3.0), obj_size=1.0)
    assert 'obj_ctr.x = -3.0' in check_vision_target(DEFAULT_LIMITS, bad)
    assert sensor_check('sonia_common/PingAngles')(ping) is None  # the driver edge dispatches them too


def test_vision_pinhole_bearing_and_range():
    a = load_vehicle('auv8', overrides={'align': {'target_width': 0.6}}).align
    f = 320.0 / math.tan(math.radians(30.0))
    heading, elevation, rng = vision_angles(a, 320.0 + f * math.tan(0.2), 240.0, f * 0.6 / 4.0)
    assert heading == pytest.approx(0.2) and elevation == pytest.approx(0.0) and rng == pytest.approx(4.0)
    assert vision_angles(CFG.align, 320.0, 240.0, 50.0)[2] is None  # target width unknown: no range


def test_outliers_are_refused_and_the_last_good_bearing_is_held():
    tr = AlignTracker(CFG.align)
    assert not tr.add('hydrophone', 1.0, LEVEL, 0.40, 0.2)  # a first ping alone proves nothing
    assert tr.current(1.0) is None
    assert tr.add('hydrophone', 3.0, LEVEL, 0.44, 0.2)
    good = tr.current(3.0)
    assert good is not None and good.psi == pytest.approx(0.42, abs=1e-3)
    assert not tr.add('hydrophone', 5.0, LEVEL, -2.0, -0.5)  # a reflection from elsewhere
    assert tr.outliers == 2 and tr.current(6.9) is good  # held between pings
    # the bearing is in the world frame: the same pinger seen after a 0.3 rad turn to starboard
    assert tr.add('hydrophone', 7.0, quat_from_euler(0.0, 0.0, 0.3), 0.12, 0.2)
    assert tr.current(7.0).psi == pytest.approx(0.42, abs=0.01)
    assert tr.current(7.0 + CFG.align.bearing_timeout + 0.1) is None  # too old to follow


def test_target_settings_are_checked():
    base = {'name': 'a', 'duration': 5.0, 'mode': 40}
    with pytest.raises(ScenarioError, match=r'pinger\.position: expected 3 finite numbers'):
        parse_scenario({**base, 'pinger': {'position': [1, 2]}}, 'a.yaml')
    with pytest.raises(ScenarioError, match=r'pinger\.outlier: a probability'):
        parse_scenario({**base, 'pinger': {'position': [1, 2, 3], 'outlier': 2}}, 'a.yaml')
    with pytest.raises(ScenarioError, match=r'vision_target\.rate: 7 Hz must divide'):
        parse_scenario({**base, 'vision_target': {'position': [1, 2, 3], 'rate': 7}}, 'a.yaml')


def test_hydrophone_scenario_faces_then_approaches_the_pinger():
    s = load_scenario('hydrophone_align')
    loop = ClosedLoop(CFG, s)
    r = loop.run()
    log = r.log
    pinger = np.array(s.pinger.position)
    t_ask = s.align_approach[0]
    facing = log.x_truth[np.searchsorted(log.t_truth, t_ask) - 1]
    assert abs(_bearing_error_deg(facing, pinger)) <= 3.0  # faced the pinger before the approach
    end = log.x_truth[-1]
    horizontal = math.hypot(*(pinger[:2] - end[:2]))
    assert horizontal <= 1.0  # the approach ended within 1 m of it (horizontally)
    assert r.metrics['align_target']['horizontal_distance_m'] == pytest.approx(horizontal, abs=1e-5)
    assert end[2] == pytest.approx(s.align_approach[1], abs=0.1)  # at the set depth
    emulator = loop.loop.targets[0]
    assert emulator.outliers >= 1 and emulator.dropped >= 1 and loop.node.align.outliers >= emulator.outliers
    assert loop.node.align.arrived and r.metrics['target_reached'] is True
    report = loop.node.health()['align']  # what /proc_control/status says (docs/status.md)
    assert report['source'] == 'hydrophone' and report['arrived'] is True and report['approach_depth'] == 2.0
    assert report['outliers'] == loop.node.align.outliers and 0 <= report['bearing_age_s'] <= 2.5
    assert r.metrics['rms_position_error_m'] is not None  # the mode publishes its reference: metrics apply


def test_vision_target_is_faced_and_approached_to_its_stop_range():
    cfg = load_vehicle('auv8', overrides={'align': {'target_width': 0.6}})
    s = parse_scenario({
        'name': 'vision_align', 'duration': 28.0, 'mode': 40, 'seed': 2,
        'start': {'position': [0, 0, 2], 'orientation': [0, 0, -10]},
        'vision_target': {'position': [5.0, 1.0, 2.0], 'width': 0.6},
        'align_approach': {'t': 6.0, 'depth': 2.0},
    })  # fmt: skip
    loop = ClosedLoop(cfg, s)
    log = loop.run().log
    target = np.array(s.vision_target.position)
    assert abs(_bearing_error_deg(log.x_truth[np.searchsorted(log.t_truth, 5.9)], target)) <= 3.0
    end = log.x_truth[-1]
    assert abs(_bearing_error_deg(end, target)) <= 3.0
    assert np.linalg.norm(target - end[:3]) == pytest.approx(cfg.align.stop_range, abs=0.3)
    assert loop.node.align.arrived and loop.loop.targets[0].sent > 100


def test_no_bearing_holds_the_pose():
    """Mode 40 without any target: the vehicle holds where it entered the mode (no bearing, nothing to face)."""
    s = parse_scenario({'name': 'none', 'duration': 6.0, 'mode': 40, 'start': {'position': [0, 0, 1]},
                        'disturbances': {'enabled': False}})  # fmt: skip
    loop = ClosedLoop(CFG, s)
    log = loop.run().log
    entered = log.x_truth[np.searchsorted(log.t_truth, 0.6), :3]  # set_mode at 0.5 s (mode 0 before: it floats up)
    assert np.max(np.abs(log.x_truth[-1, :3] - entered)) < 0.05
    assert abs(math.degrees(yaw_of(log.x_truth[-1, 3:7]))) < 1.0
    assert loop.node.align.good is None
