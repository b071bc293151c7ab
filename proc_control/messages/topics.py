"""The topic map: every topic the stack speaks, by logical key, with SONIA's names as defaults.

This is the only place a topic name is written. Remap with ``TopicMap.default().remapped({"imu": "/my/imu"})``
or from configuration (``topics:`` in a vehicle YAML), or with ROS-style ``/a:=/b`` pairs.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

from proc_control.messages.errors import MessageError


@dataclass(frozen=True)
class TopicSpec:
    """One entry of the topic map: the key the code uses, the ROS name, the type, latching and direction."""

    key: str
    name: str
    typename: str
    latched: bool = False
    # 'in' = the control process subscribes, 'out' = it publishes, 'driver' = a driver publishes it and the control
    # process neither subscribes nor advertises it (its ROS bridge takes only 'in' and 'out')
    direction: str = 'in'
    # Drop policy of an input arriving over ROS 1: of the frames one socket read brings, only the newest ``in_queue``
    # are decoded (rospy's subscriber queue_size); None decodes them all. On the bus every input then has a queue of
    # 100 messages, the oldest dropped when full (proc_control.messages.bus).
    in_queue: int | None = None
    # Over ROS 1, messages of this input closer than 1/max_rate s to the last one taken are dropped undecoded (None:
    # no limit), so that a flood costs at most max_rate decodes and callbacks a second.
    max_rate: float | None = None
    # Over ROS 1, a message of this input longer than max_bytes is dropped undecoded (None: no limit): decoding is
    # pure Python, ~14 µs per waypoint, and a 10 000-pose MultiAddPose took 0.14 s of the interpreter.
    max_bytes: int | None = None
    # Over ROS 1, take this input from one publisher only (None: from all): the first to deliver owns it; another
    # publisher's messages are dropped undecoded, counted and reported to the node (health: degraded
    # ``<key>_second_publisher``) while the owner is connected and for sole_release s after it left; the owner's
    # caller id is always taken (a driver restarted under its name). Against a second node flooding plausible values.
    sole_release: float | None = None


SENSOR_QUEUE = 200  # frames per socket read: 1 s of a 200 Hz IMU (a loaded sender bursts); beyond, a flood, undecoded
SENSOR_MAX_RATE = 500.0  # Hz: 2.5 times the VN-100's 200 Hz binary output, 25 times the DVL's and the depth's
SENSOR_RELEASE = 5.0  # s a sensor topic waits for its driver to come back (restart) before another publisher may own it
VISION_QUEUE = 10  # frames per socket read of a vision target: the newest matter, a camera gives <= 60 a second
VISION_MAX_RATE = 100.0  # Hz: beyond any of SONIA's cameras' frame rates


def _s(key: str, name: str, typename: str, direction: str = 'in', latched: bool = False) -> TopicSpec:
    return TopicSpec(key, name, typename, latched, direction)


def _bounded(key: str, name: str, typename: str, max_bytes: int) -> TopicSpec:
    return TopicSpec(key, name, typename, max_bytes=max_bytes)


def _sensor(key: str, name: str, typename: str) -> TopicSpec:
    return TopicSpec(key, name, typename, in_queue=SENSOR_QUEUE, max_rate=SENSOR_MAX_RATE, sole_release=SENSOR_RELEASE)


_DEFAULTS: tuple[TopicSpec, ...] = (
    # sensors and commands the control process subscribes to (sonia-interface.md); commands are all decoded (a
    # burst of waypoints must not lose any), sensors keep their newest SENSOR_QUEUE frames per socket read, at most
    # SENSOR_MAX_RATE messages a second, from one publisher (sole_release)
    _sensor('imu', '/provider_imu/imu_info', 'sensor_msgs/Imu'),
    _sensor('dvl', '/provider_dvl/dvl_velocity', 'sonia_common/BodyVelocityDVL'),
    _sensor('depth', '/provider_depth/depth', 'std_msgs/Float32'),
    _sensor('odometry_in', '/proc_navigation/odom', 'nav_msgs/Odometry'),
    _sensor('ping', '/proc_hydro/ping', 'sonia_common/PingAngles'),
    # a vision target for the alignment mode (docs/alignment.md): what proc_image_processing's filters publish
    # (centre and size in pixels), on the topic of the filter chain that finds the target
    TopicSpec(
        'vision_target',
        '/proc_image_processing/align_target',
        'sonia_common/FilterchainTargetAngle',
        in_queue=VISION_QUEUE,
        max_rate=VISION_MAX_RATE,
        sole_release=SENSOR_RELEASE,
    ),
    _s('set_mode', '/proc_control/set_mode', 'std_msgs/UInt8'),
    _s('kill_switch', '/provider_kill_mission/kill_switch_msg', 'std_msgs/Bool', latched=True),
    _s('mission_switch', '/provider_kill_mission/mission_switch_msg', 'std_msgs/Bool', latched=True),
    _s('reset_pos', '/proc_nav/reset_pos', 'std_msgs/Bool'),
    _s('dry_run', '/telemetry/dry_run', 'std_msgs/Bool'),
    _s('reset_trajectory', '/proc_control/reset_trajectory', 'std_msgs/Bool'),
    # thrusters declared failed (this project's input; SONIA's MpcInfo reports them in thrusters_status): one value
    # per thruster T1..Tn, 1 = failed; latched. The MPC then keeps their thrust at 0 and the others carry the vehicle.
    _s('thrusters_failed', '/proc_control/thrusters_failed', 'std_msgs/UInt8MultiArray', latched=True),
    _s('start_simulation', '/proc_simulation/start_simulation', 'geometry_msgs/Pose'),
    _s('initial_condition', '/initial_condition', 'geometry_msgs/Pose'),
    _s('spacenav', '/spacenav/twist', 'geometry_msgs/Twist'),
    # planner samples: 1 MiB is ~6 900 samples with velocities and accelerations (11.5 min at 10 Hz)
    _bounded(
        'send_trajectory_list',
        '/proc_planner/send_trajectory_list',
        'trajectory_msgs/MultiDOFJointTrajectoryPoint',
        1 << 20,
    ),
    _s('add_pose', '/proc_control/add_pose', 'sonia_common/AddPose'),
    # 64 KiB is ~1 100 waypoints of 59 bytes; the node refuses more than trajectory/max_waypoints anyway
    _bounded('multi_addpose', '/proc_planner/send_multi_addpose', 'sonia_common/MultiAddPose', 1 << 16),
    _s('set_mpc_gains', '/proc_control/set_mpc_gains', 'sonia_common/MpcGains'),
    # alignment mode: approach the target at this depth (m, positive down); a negative value: face it only
    _s('align_approach', '/proc_control/align_approach', 'std_msgs/Float32'),
    # the seed's (2021) MATLAB node topics
    _s('seed_add_pose', '/proc_control_matlab/add_pose', 'sonia_common/AddPose'),
    _s('compute_trajectory', '/proc_control_matlab/compute_trajectory', 'std_msgs/Bool'),
    _s('clear_waypoints', '/proc_control_matlab/clear_waypoints', 'std_msgs/Bool'),
    # what the control process publishes
    _s('auv_states', '/proc_nav/auv_states', 'nav_msgs/Odometry', 'out'),
    _s('thruster_pwm', '/provider_thruster/thruster_pwm', 'std_msgs/UInt16MultiArray', 'out'),
    _s('thruster_newton', '/telemetry/thruster_newton', 'std_msgs/Int8MultiArray', 'out'),
    _s('controller_info', '/proc_control/controller_info', 'sonia_common/MpcInfo', 'out'),
    _s('current_target', '/proc_control/current_target', 'geometry_msgs/Pose', 'out'),
    _s('sensor_on', '/proc_control/sensor_on', 'std_msgs/Bool', 'out'),
    _s('target_reached', '/proc_control/target_reached', 'std_msgs/Bool', 'out'),
    _s('seed_target_reached', '/proc_control_matlab/target_reached', 'std_msgs/Bool', 'out'),
    _s('status', '/proc_control/status', 'std_msgs/String', 'out', latched=True),
    # this stack's own diagnostics: the exact (unrounded) thrust, the reference sample, the solver time
    _s('thrust_command', '/proc_control/thrust_command', 'std_msgs/Float64MultiArray', 'out'),
    _s('reference', '/proc_control/reference', 'nav_msgs/Odometry', 'out'),
    _s('mpc_solve_time', '/proc_control/mpc_solve_time', 'std_msgs/Float32', 'out'),
    _s('pos_rot', '/pos_rot', 'geometry_msgs/Pose', 'out'),
    _s('gazebo_model_state', '/gazebo/set_model_state', 'gazebo_msgs/ModelState', 'out'),
    # published by the DVL driver besides 'dvl': altitude (m, mean of the beams that detected the bottom) and the
    # four beam ranges (m, NaN for a beam without detection)
    _s('dvl_altitude', '/provider_dvl/dvl_altitude', 'std_msgs/Float32', 'driver'),
    _s('dvl_ranges', '/provider_dvl/dvl_ranges', 'std_msgs/Float32MultiArray', 'driver'),
    # drivers and simulator
    _s('rs485_tx', '/interface_rs485/dataRx', 'sonia_common/SendRS485Msg', 'out'),
    _s('sim_truth', '/proc_simulation/true_state', 'nav_msgs/Odometry', 'out'),
    # the simulator's disturbance τ_E (body frame, N and N·m) at the truth rate, when the scenario has disturbances
    _s('sim_disturbance', '/proc_simulation/disturbance', 'geometry_msgs/WrenchStamped', 'out'),
)


@dataclass(frozen=True)
class TopicMap:
    """Immutable mapping logical key -> TopicSpec."""

    specs: Mapping[str, TopicSpec]

    @classmethod
    def default(cls) -> TopicMap:
        return cls(MappingProxyType({s.key: s for s in _DEFAULTS}))

    def __getitem__(self, key: str) -> TopicSpec:
        try:
            return self.specs[key]
        except KeyError:
            raise MessageError(f'unknown topic key {key!r}; known: {", ".join(sorted(self.specs))}') from None

    def __iter__(self) -> Iterator[TopicSpec]:
        return iter(self.specs.values())

    def name(self, key: str) -> str:
        return self[key].name

    def by_name(self, name: str) -> TopicSpec | None:
        return next((s for s in self.specs.values() if s.name == name), None)

    def remapped(self, remaps: Mapping[str, str]) -> TopicMap:
        """Remap by logical key (``imu``) or by current name (``/provider_imu/imu_info``) to a new name."""
        specs = dict(self.specs)
        for src, dst in remaps.items():
            if not isinstance(dst, str) or not dst.startswith('/'):
                raise MessageError(f'topic remap {src!r}: target must be an absolute name, got {dst!r}')
            spec = specs.get(src) or self.by_name(src)
            if spec is None:
                raise MessageError(f'topic remap {src!r}: no such topic key or name')
            specs[spec.key] = replace(spec, name=dst)
        return TopicMap(MappingProxyType(specs))


def parse_remap_args(args: list[str]) -> dict[str, str]:
    """``['/a:=/b', 'imu:=/x']`` -> ``{'/a': '/b', 'imu': '/x'}`` with a clear error on a malformed pair."""
    out: dict[str, str] = {}
    for arg in args:
        src, sep, dst = arg.partition(':=')
        if not sep or not src or not dst:
            raise MessageError(f'malformed remap {arg!r}: expected FROM:=TO')
        out[src] = dst
    return out
