"""The control process driven through the bus only: modes, kill switch, dry run, sensor timeouts, odometry input.

The plant here is the model integrated with RK4 and the sensors are the simulator's emulation (sim.sensors), on a
simulated clock: the node cannot tell it from the vehicle.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types
from proc_control.model import VehicleModel, rk4_step
from proc_control.node import ControlNode, NodeOptions, NodeStatus
from sim.sensors import EmulatedSensors

TYPES = default_types()
CFG = load_vehicle('auv8')
TOPICS = TopicMap.default()
START_DEPTH = 0.5
PLANT_DT = 0.01  # 100 Hz plant and IMU; DVL and depth every 5 ticks (20 Hz)


@dataclass
class Rig:
    """Plant + emulated sensors + node on one simulated clock; ``silent`` mutes sensors by name."""

    node: ControlNode
    bus: Bus
    x: np.ndarray
    silent: set = field(default_factory=set)
    outputs: dict = field(default_factory=dict)
    k: int = 0

    def run_for(self, seconds: float) -> None:
        Executor(self.bus).run_until(self.bus.clock.now() + seconds)

    def send(self, key: str, msg) -> None:
        self.bus.publish(TOPICS.name(key), msg)
        self.bus.spin_once()

    def mode(self, n: int) -> None:
        self.send('set_mode', TYPES.new('std_msgs/UInt8', data=n))

    def kill(self, killed: bool) -> None:
        self.send('kill_switch', TYPES.new('std_msgs/Bool', data=not killed))

    def last(self, key: str):
        return self.outputs[key][-1] if self.outputs.get(key) else None


def make_rig(state_from: str = 'sensors', x0: np.ndarray | None = None, cfg=CFG) -> Rig:
    clock = SimClock(0.0)
    bus = Bus(TYPES, clock)
    node = ControlNode(cfg, bus, TOPICS, NodeOptions(state_from=state_from))
    model = VehicleModel.from_physics(cfg.physics)
    x = np.zeros(13)
    x[2], x[3] = START_DEPTH, 1.0  # below the surface: a trajectory that starts above it is refused (status 1)
    if x0 is not None:
        x = x0.copy()
    rig = Rig(node, bus, x)
    thrust = {'u': np.zeros(8)}
    for key in (
        'thruster_pwm',
        'thrust_command',
        'controller_info',
        'target_reached',
        'status',
        'auv_states',
        'sensor_on',
    ):
        spec = TOPICS[key]
        rig.outputs[key] = []
        bus.subscribe(spec.name, spec.typename, rig.outputs[key].append, queue_size=None)
    bus.subscribe(
        TOPICS.name('thrust_command'), 'std_msgs/Float64MultiArray', lambda m: thrust.update(u=np.array(m.data))
    )
    sensors = EmulatedSensors(cfg, bus, TOPICS, (1, 5, 5), PLANT_DT)
    odom = bus.advertise(TOPICS.name('odometry_in'), 'nav_msgs/Odometry')

    def step(t: float) -> None:
        x_prev = rig.x
        rig.x = rk4_step(model, rig.x, thrust['u'], PLANT_DT)
        rig.k += 1
        if state_from == 'odometry':
            if rig.k % 2 == 0:
                odom.publish(node._odometry(t, rig.x, 'odom'))
            return
        if 'imu' not in rig.silent:
            bus.publish(TOPICS.name('imu'), sensors.imu_message(t, rig.x, x_prev))
        if rig.k % 5 == 0 and 'dvl' not in rig.silent:
            bus.publish(TOPICS.name('dvl'), sensors.dvl_message(t, rig.x))
        if rig.k % 5 == 0 and 'depth' not in rig.silent:
            bus.publish(TOPICS.name('depth'), sensors.depth_message(rig.x))

    clock.add_timer(PLANT_DT, step)
    return rig


def _all_neutral(msg) -> bool:
    return list(msg.data) == [1500] * 8


def test_idle_until_sensors_and_set_mode_before_sensor_on_is_refused() -> None:
    rig = make_rig()
    rig.silent |= {'imu', 'dvl', 'depth'}
    rig.mode(10)
    assert rig.node.mode == 0 and rig.node.refusals == 1
    rig.run_for(0.5)
    assert rig.node.status == NodeStatus.WAITING_FOR_SENSORS
    assert all(_all_neutral(m) for m in rig.outputs['thruster_pwm'])
    rig.silent.clear()
    rig.run_for(0.5)
    assert rig.node.sensor_on
    rig.mode(10)
    assert rig.node.mode == 10


def test_mode_sequence_and_unknown_mode_is_refused(caplog: pytest.LogCaptureFixture) -> None:
    x0 = np.zeros(13)
    x0[2], x0[3] = 1.0, 1.0
    rig = make_rig(x0=x0)
    rig.run_for(0.5)
    for number in (0, 2, 1, 2):
        rig.mode(number)
        assert rig.node.mode == number
        assert (
            rig.node.cfg.modes[number].behaviour
            == ('idle', 'trajectory', 'spacenav', 'trajectory')[(0, 2, 1, 2).index(number)]
        )
        rig.run_for(0.5)
    # trajectory mode with no trajectory holds the pose it entered with
    held = rig.node.hold[0:3].copy()
    rig.run_for(5.0)
    assert np.linalg.norm(rig.x[0:3] - held) < 0.03
    with caplog.at_level(logging.WARNING, logger='proc_control.node'):
        rig.mode(7)
    assert rig.node.mode == 2
    assert any('set_mode 7 refused: not in the mode table' in r.getMessage() for r in caplog.records)


def _submerge_waypoint(z: float = 1.0, yaw: float = 0.0):
    return TYPES.new(
        'sonia_common/AddPose',
        position=TYPES.new('geometry_msgs/Point', x=0.0, y=0.0, z=z),
        orientation=TYPES.new('geometry_msgs/Vector3', x=0.0, y=0.0, z=yaw),
        frame=0,
        speed=0,
        fine=0.0,
        rotation=True,
    )


def test_kill_mid_trajectory_neutralises_on_next_output_and_release_keeps_mode_0() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0))
    rig.run_for(3.0)
    assert rig.x[2] > START_DEPTH + 0.05, 'the vehicle should have started down'
    assert not _all_neutral(rig.last('thruster_pwm'))
    n_before = len(rig.outputs['thruster_pwm'])
    rig.kill(True)
    assert _all_neutral(rig.outputs['thruster_pwm'][n_before]), 'the very next PWM output is neutral'
    rig.run_for(1.0)
    assert all(_all_neutral(m) for m in rig.outputs['thruster_pwm'][n_before:])
    assert rig.node.mode == 0
    rig.mode(11)
    assert rig.node.mode == 0, 'set_mode is refused while killed'
    rig.kill(False)
    rig.run_for(1.0)
    assert rig.node.mode == 0 and all(_all_neutral(m) for m in rig.outputs['thruster_pwm'][n_before:])
    rig.mode(11)
    assert rig.node.mode == 11


def test_single_waypoint_reaches_target_and_reports_it() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0, 90.0))
    rig.run_for(40.0)
    assert abs(rig.x[2] - 1.0) < 0.05
    yaw = math.atan2(2 * (rig.x[3] * rig.x[6] + rig.x[4] * rig.x[5]), 1 - 2 * (rig.x[5] ** 2 + rig.x[6] ** 2))
    assert abs(math.degrees(yaw) - 90.0) < 3.0
    assert rig.node.target_reached and rig.last('target_reached').data
    info = rig.last('controller_info')
    assert info.target_reached and info.mpc_mode == 11 and info.is_mpc_alive


def test_imu_silence_gives_neutral_thrust_and_status_then_resumes() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0))
    rig.run_for(2.0)
    rig.silent.add('imu')
    n0 = len(rig.outputs['thruster_pwm'])
    rig.run_for(0.5)
    late = rig.outputs['thruster_pwm'][n0 + 3 :]  # imu_timeout is 0.2 s: from the third step on
    assert late and all(_all_neutral(m) for m in late)
    assert rig.node.status == NodeStatus.IMU_TIMEOUT
    assert not rig.node.health()['healthy']
    rig.silent.clear()
    rig.run_for(0.5)
    assert rig.node.status != NodeStatus.IMU_TIMEOUT and not _all_neutral(rig.last('thruster_pwm'))


def test_dvl_silence_holds_on_the_model_then_goes_neutral() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0))
    rig.run_for(2.0)
    rig.silent.add('dvl')
    rig.run_for(1.0)
    assert rig.node.status == NodeStatus.DVL_HOLD and not _all_neutral(rig.last('thruster_pwm'))
    rig.run_for(CFG.safety.dvl_hold_time + 0.2)
    assert rig.node.status == NodeStatus.DVL_LOST and _all_neutral(rig.last('thruster_pwm'))
    rig.silent.clear()
    rig.run_for(0.5)
    assert rig.node.status not in (NodeStatus.DVL_LOST, NodeStatus.DVL_HOLD)


def test_invalid_dvl_sample_is_ignored() -> None:
    rig = make_rig()
    rig.run_for(0.5)
    before = rig.node.estimator.state()[7:10].copy()
    for bad in (12.0, float('nan'), -32.768):
        rig.send('dvl', TYPES.new('sonia_common/BodyVelocityDVL', xVelBtm=bad, yVelBtm=0.0, zVelBtm=0.0))
    assert np.allclose(rig.node.estimator.state()[7:10], before)
    assert rig.node.estimator.counters.rejected_dvl == 3


def test_dry_run_publishes_newtons_but_no_pwm() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.send('dry_run', TYPES.new('std_msgs/Bool', data=True))
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0))
    n_pwm, n_newton = len(rig.outputs['thruster_pwm']), len(rig.outputs['thrust_command'])
    rig.run_for(1.0)
    assert len(rig.outputs['thruster_pwm']) == n_pwm
    assert len(rig.outputs['thrust_command']) - n_newton == 10
    assert np.any(np.abs(rig.last('thrust_command').data) > 0.5)


def test_odometry_input_instead_of_sensors() -> None:
    rig = make_rig(state_from='odometry')
    rig.run_for(0.3)
    assert rig.node.sensor_on
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(1.0))
    rig.run_for(25.0)
    assert abs(rig.x[2] - 1.0) < 0.05


def test_thrust_is_always_finite_and_within_bounds() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.send('add_pose', _submerge_waypoint(2.0, 170.0))
    rig.run_for(10.0)
    thrusts = np.array([m.data for m in rig.outputs['thrust_command']])
    assert np.all(np.isfinite(thrusts))
    assert thrusts.max() <= CFG.mpc.tmax + 1e-9 and thrusts.min() >= CFG.mpc.tmin - 1e-9
    pwm = np.array([m.data for m in rig.outputs['thruster_pwm']])
    assert pwm.min() >= 1100 and pwm.max() <= 1900


def test_two_runs_are_identical() -> None:
    def run() -> list[bytes]:
        rig = make_rig()
        rig.run_for(0.3)
        rig.mode(11)
        rig.send('add_pose', _submerge_waypoint(1.0, 45.0))
        rig.run_for(5.0)
        return [TYPES.serialize(m) for m in rig.outputs['thrust_command']]

    assert run() == run()


def test_spacenav_velocity_mode_tracks_the_scaled_twist() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(19)
    twist = TYPES.new('geometry_msgs/Twist', linear=TYPES.new('geometry_msgs/Vector3', x=0.3))
    rig.send('spacenav', twist)
    rig.run_for(15.0)
    # linear.x = 0.3 of the vehicle's 1 m/s limit -> u ≈ 0.3 m/s, no sideways speed
    assert abs(rig.x[7] - 0.3 * CFG.mpc.max_linear_velocity) < 0.05
    assert abs(rig.x[8]) < 0.05
    info = rig.last('controller_info')
    assert list(info.currentGains.OV) == list(CFG.mpc.gains['c19'].ov)


def test_spacenav_seed2021_rule_takes_each_axis_as_the_velocity() -> None:
    """Tableau 13 (profile seed2021) against SONIA's later rule (auv8.yaml), on the same twist."""
    from proc_control.node import spacenav_velocity

    seed = load_vehicle('auv8', profile='seed2021')
    assert CFG.manual.spacenav == 'sonia' and seed.manual.spacenav == 'seed2021'
    tw = np.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.25])
    np.testing.assert_allclose(spacenav_velocity(seed, tw), tw)
    np.testing.assert_allclose(spacenav_velocity(CFG, tw), [0.3, -0.2, 0.1, -0.1, 0.08, -0.05])
    with pytest.raises(ValueError, match='manual/spacenav: expected one of sonia, seed2021'):
        load_vehicle('auv8', overrides={'manual': {'spacenav': 'seed'}})
    # and through the bus: yaw rate 0.15 of the stick is +0.15 rad/s with the seed's rule, −0.03 rad/s with SONIA's
    for cfg, expected in ((seed, 0.15), (CFG, -0.03)):
        rig = make_rig(cfg=cfg)
        rig.run_for(0.3)
        rig.mode(19)
        twist = TYPES.new('geometry_msgs/Twist', angular=TYPES.new('geometry_msgs/Vector3', z=0.15))
        rig.send('spacenav', twist)
        rig.run_for(12.0)
        assert abs(rig.x[12] - expected) < 0.02, (cfg.source, rig.x[12])


def test_planner_trajectory_points_are_followed() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(10)
    tp = TYPES
    transforms = [
        tp.new(
            'geometry_msgs/Transform',
            translation=tp.new('geometry_msgs/Vector3', x=0.0, y=0.0, z=START_DEPTH + 0.01 * k),
            rotation=tp.new('geometry_msgs/Quaternion', w=1.0),
        )
        for k in range(51)
    ]
    point = tp.new('trajectory_msgs/MultiDOFJointTrajectoryPoint', transforms=transforms)
    rig.send('send_trajectory_list', point)
    assert rig.node.refusals == 0
    rig.run_for(15.0)
    assert abs(rig.x[2] - (START_DEPTH + 0.5)) < 0.03


def test_seed_topics_queue_compute_and_clear_waypoints() -> None:
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(2)  # the seed's trajectory mode
    rig.send('seed_add_pose', _submerge_waypoint(1.0))
    rig.send('seed_add_pose', _submerge_waypoint(1.2, 30.0))
    assert rig.node.trajectory.horizon(1) is None and len(rig.node.trajectory.pending) == 2
    rig.send('compute_trajectory', TYPES.new('std_msgs/Bool', data=True))
    assert rig.node.trajectory.horizon(1) is not None and rig.node.trajectory.pending == ()
    rig.run_for(30.0)
    assert abs(rig.x[2] - 1.2) < 0.05 and rig.node.target_reached
    rig.send('seed_add_pose', _submerge_waypoint(2.0))
    rig.send('clear_waypoints', TYPES.new('std_msgs/Bool', data=True))
    rig.send('compute_trajectory', TYPES.new('std_msgs/Bool', data=True))
    assert rig.node.trajectory.pending == ()
    rig.run_for(3.0)
    assert abs(rig.x[2] - 1.2) < 0.05, 'cleared waypoints are not computed: the vehicle stays at 1.2 m'
    rig.send('seed_add_pose', _submerge_waypoint(9.0))  # deeper than max_depth 5 m: SONIA's −6, on compute
    rig.send('compute_trajectory', TYPES.new('std_msgs/Bool', data=True))
    assert rig.node.refusals == 1 and rig.node.trajectory.pending == ()


def test_seed_clear_waypoints_keeps_the_running_trajectory_reset_trajectory_drops_it() -> None:
    """Tableau 11: /proc_control_matlab/clear_waypoints empties the waypoints list only; SONIA's
    /proc_control/reset_trajectory drops the trajectory being followed."""
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(2)
    rig.send('seed_add_pose', _submerge_waypoint(1.5))
    rig.send('compute_trajectory', TYPES.new('std_msgs/Bool', data=True))
    rig.run_for(2.0)
    running = rig.node.trajectory.remaining
    assert running > 0
    rig.send('seed_add_pose', _submerge_waypoint(3.0))
    rig.send('clear_waypoints', TYPES.new('std_msgs/Bool', data=True))
    assert rig.node.trajectory.pending == () and rig.node.trajectory.remaining == running
    rig.send('clear_waypoints', TYPES.new('std_msgs/Bool', data=False))  # false: not used (Tableau 11)
    rig.run_for(25.0)
    assert abs(rig.x[2] - 1.5) < 0.05 and rig.node.target_reached, 'the running trajectory went on to 1.5 m'
    rig.send('seed_add_pose', _submerge_waypoint(2.5))
    rig.send('compute_trajectory', TYPES.new('std_msgs/Bool', data=True))
    rig.run_for(2.0)
    depth = rig.x[2]
    assert rig.node.trajectory.remaining > 0 and depth > 1.5
    rig.send('reset_trajectory', TYPES.new('std_msgs/Bool', data=True))
    assert rig.node.trajectory.horizon(1) is None
    rig.run_for(6.0)
    assert rig.x[2] < 2.3, 'reset_trajectory stopped the descent to 2.5 m: the vehicle holds where it was'


def test_sensor_on_is_published_the_moment_it_turns_true() -> None:
    """Not only at the 1 Hz info rate: whoever waits for sensor_on on the bus (a replay, a mission) hears it at once."""
    rig = make_rig()
    rig.silent |= {'imu', 'dvl', 'depth'}
    rig.run_for(1.05)  # one info round: sensor_on false
    assert [m.data for m in rig.outputs['sensor_on']] == [False]
    t0 = rig.bus.clock.now()
    rig.silent.discard('imu')
    rig.run_for(0.02)
    assert [m.data for m in rig.outputs['sensor_on']] == [False]  # the IMU alone is not enough
    rig.silent.discard('dvl')
    rig.run_for(0.05)  # the first DVL message (every 5th plant tick)
    assert [m.data for m in rig.outputs['sensor_on']] == [False, True]
    assert rig.bus.clock.now() - t0 < 0.1 and rig.node.sensor_on
    rig.run_for(1.0)
    assert [m.data for m in rig.outputs['sensor_on']] == [False, True, True]  # then at the info rate, once


def test_an_attitude_loss_is_never_silent(caplog: pytest.LogCaptureFixture) -> None:
    """Holding a level pose, the vehicle knocked to 90° of roll: farther than safety.attitude_loss_deg (30°) for
    attitude_loss_time (2 s) is an attitude loss — health unhealthy, logged once — until it is back within 30°."""
    rig = make_rig()
    rig.run_for(0.3)
    rig.mode(11)
    rig.run_for(1.0)
    assert rig.node.health()['attitude'] == {'error_deg': pytest.approx(0.0, abs=1.0), 'lost': False}
    rig.x[3:7] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]  # a 90° roll, e.g. a collision
    with caplog.at_level(logging.ERROR, logger='proc_control.node'):
        rig.run_for(1.5)
        assert rig.node.health()['attitude']['error_deg'] > 30.0 and not rig.node.health()['attitude']['lost']
        rig.run_for(1.0)  # > 2 s beyond 30° (the MPC brings it back at max_angular_velocity = 0.2 rad/s at most)
        report = rig.node.health()
        assert report['attitude']['lost'] and not report['healthy']
        assert next(r.message for r in caplog.records if 'attitude lost' in r.message).startswith('proc_control: ')
    rig.run_for(12.0)
    report = rig.node.health()
    assert report['attitude']['error_deg'] < 5.0 and not report['attitude']['lost']
    assert sum('attitude lost' in r.message for r in caplog.records) == 1
