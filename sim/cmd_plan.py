"""``python -m sim plan SCENARIO --vehicle auv8``: a scripted scenario as a pool crew follows it.

Prints the safety limits, the ``rosbag record`` line (the topics ``bag_tools identify`` reads, by the vehicle's topic
map), then each segment: start and end time, mode and behaviour, the
waypoint to send, each twist change (normalised /spacenav/twist values) and the ``rostopic pub`` commands that send
them. ``--json`` prints the same as one JSON object. ``sim run`` executes the same segments (sim.runner).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle

PRBS_COMPACT = 12  # a signal of more levels prints its levels as a string of + / - / 0 (the times follow from hold)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from sim.scenario import shipped_scenarios

    parser.add_argument('scenario', help=f'shipped scenario ({", ".join(shipped_scenarios())}) or a scenario YAML')
    parser.add_argument('--vehicle', default='auv8', help='auv8, auv7 or a vehicle YAML (default auv8)')
    parser.add_argument('--bag', default=None, help='name of the bag in the rosbag record line (default SCENARIO.bag)')
    parser.add_argument('--json', action='store_true', help='print the plan as one JSON object')


def record_topics(cfg: Any, simulation: bool = False) -> list[str]:
    """The topic names ``bag_tools identify`` reads (bag_tools.identify_data.RECORD_KEYS) in the vehicle's topic map,
    and the true state in simulation."""
    from bag_tools.identify_data import RECORD_KEYS
    from sim.runner import topic_map

    topics = topic_map(cfg)
    return [topics.name(k) for k in (*RECORD_KEYS, *(('sim_truth',) if simulation else ()))]


def _twist_yaml(v: np.ndarray) -> str:
    f = [f'{float(a):.4g}' for a in v]
    return f'{{linear: {{x: {f[0]}, y: {f[1]}, z: {f[2]}}}, angular: {{x: {f[3]}, y: {f[4]}, z: {f[5]}}}}}'


def build_plan(cfg: Any, scenario: Any, bag: str | None = None) -> dict[str, Any]:
    """The plan of a scripted scenario as data (what ``--json`` prints)."""
    from sim.runner import net_buoyancy_twist, topic_map
    from sim.segments import AXES, WAYPOINT_DELAY

    topics = topic_map(cfg)
    trim = net_buoyancy_twist(cfg)
    mpc, man = cfg.mpc, cfg.manual
    segments = []
    for seg in scenario.segments:
        behaviour = str(cfg.modes[seg.mode].behaviour)
        row: dict[str, Any] = {
            'name': seg.name, 'start_s': round(seg.start, 3), 'end_s': round(seg.end, 3),
            'duration_s': round(seg.duration, 3), 'mode': seg.mode, 'behaviour': behaviour, 'note': seg.note,
            'commands': [f'rostopic pub -1 {topics.name("set_mode")} std_msgs/UInt8 "data: {seg.mode}"'],
        }  # fmt: skip
        if seg.waypoint is not None:
            p, o = seg.waypoint.position, seg.waypoint.orientation
            row['waypoint'] = {'position': [float(a) for a in p], 'orientation_deg': [float(a) for a in o]}
            row['commands'].append(
                f'(after {WAYPOINT_DELAY:g} s) rostopic pub -1 {topics.name("add_pose")} sonia_common/AddPose '
                f'"{{position: {{x: {p[0]:g}, y: {p[1]:g}, z: {p[2]:g}}}, orientation: {{x: {o[0]:g}, y: {o[1]:g}, '
                f'z: {o[2]:g}}}, frame: 0, speed: 0, fine: 0.0, rotation: true}}"'
            )
        twists = seg.twists(trim)
        if twists:
            row['twists'] = [
                {'t_s': round(t - seg.start, 3), 'twist': [round(float(a), 4) for a in v]} for t, v in twists
            ]
        if seg.trim is not None:
            row['trim'] = [round(float(a), 4) for a in seg.trim_values(trim)]
        if seg.signal is not None:
            s = seg.signal
            row['signal'] = {'axis': AXES[s.axis], 'kind': s.kind, 'hold_s': s.hold, 'levels': list(s.levels)}
        if twists and (seg.signal is None or len(seg.signal.levels) <= PRBS_COMPACT):
            row['commands'] += [
                f'(at +{t - seg.start:g} s) rostopic pub -1 {topics.name("spacenav")} geometry_msgs/Twist '
                f'"{_twist_yaml(v)}"'
                for t, v in twists
            ]
        segments.append(row)
    safety = scenario.safety
    limits = None
    if safety is not None:
        limits = {
            'max_depth_m': safety.max_depth, 'min_depth_m': safety.min_depth, 'max_speed_m_s': safety.max_speed,
            'max_rate_rad_s': safety.max_rate, 'max_tilt_deg': safety.max_tilt_deg,
        }  # fmt: skip
    bag = bag or f'{scenario.name}.bag'
    return {
        'scenario': scenario.name,
        'description': scenario.description,
        'vehicle': cfg.source,
        'duration_s': round(scenario.segments[-1].end, 3),
        'safety': limits,
        'scales': {
            'spacenav_velocity': [mpc.max_linear_velocity] * 3 + [mpc.max_angular_velocity] * 3,
            'open_loop_wrench': [man.max_force] * 3 + [man.max_torque] * 3,
            'net_buoyancy_n': round(cfg.physics.buoyancy - cfg.physics.weight, 3),
            'buoyancy_trim': round(trim, 4),
        },
        'record': f'rosbag record -O {bag} ' + ' '.join(record_topics(cfg)),
        'record_simulation': f'rosbag record -O {bag} ' + ' '.join(record_topics(cfg, simulation=True)),
        'segments': segments,
    }


def run(args: argparse.Namespace) -> int:
    from sim.runner import scenario_problem
    from sim.scenario import ScenarioError, load_scenario

    try:
        cfg = load_vehicle(args.vehicle)
        scenario = load_scenario(args.scenario)
    except (ConfigError, ScenarioError) as exc:
        raise CommandError(str(exc)) from None
    if not scenario.segments:
        raise CommandError(f'{scenario.source}: has no segments (a plan is printed for a scripted scenario)')
    problem = scenario_problem(cfg, scenario)
    if problem:
        raise CommandError(problem)
    plan = build_plan(cfg, scenario, args.bag)
    if args.json:
        print_json(plan)
    else:
        sys.stdout.write(format_plan(plan))
    return 0


def format_plan(plan: dict[str, Any]) -> str:
    """The plan as text, in the order the crew does it."""
    lines = [
        f'Test plan {plan["scenario"]} for {plan["vehicle"]}: {plan["description"]}',
        f'Total {plan["duration_s"]:g} s ({plan["duration_s"] / 60:.1f} min) after the mode is first set.',
        '',
    ]
    sc = plan['scales']
    lines += [
        'Twists are /spacenav/twist values in [-1, 1] (surge, sway, heave, roll, pitch, yaw):',
        f'  spacenav modes (19): the MPC follows velocity = twist x {sc["spacenav_velocity"]} (m/s, rad/s; angular '
        'axes negated, as SONIA)',
        f'  open-loop modes (20/21): wrench = twist x {sc["open_loop_wrench"]} (N, N.m), no feedback',
        f'  trim "buoyancy" = heave {sc["buoyancy_trim"]:+g} (the file\'s net buoyancy {sc["net_buoyancy_n"]:g} N); '
        'in the pool use the mean heave thrust of the first hold / max_force instead.',
        '',
    ]
    s = plan['safety']
    if s:
        lines += [
            'SAFETY: kill the vehicle (kill switch) if any of these is exceeded:',
            f'  depth > {s["max_depth_m"]:g} m, or < {s["min_depth_m"]:g} m during an excitation segment; '
            f'speed > {s["max_speed_m_s"]:g} m/s; angular rate > {s["max_rate_rad_s"]:g} rad/s; roll or pitch > '
            f'{s["max_tilt_deg"]:g} deg. Clear the water volume around the vehicle (about 3 m each way).',
            '',
        ]
    lines += [
        'Before the first segment, start the recording (on the vehicle, against its ROS master):',
        f'  {plan["record"]}',
        '  (in simulation, add the true state: ' + plan['record_simulation'].split()[-1] + ')',
        'Release the kill switch; then for each segment, at its start time:',
        '',
    ]
    for i, seg in enumerate(plan['segments'], 1):
        lines.append(
            f'{i:2d}. t = {seg["start_s"]:7.1f} .. {seg["end_s"]:7.1f} s ({seg["duration_s"]:g} s)  '
            f'{seg["name"]}: mode {seg["mode"]} ({seg["behaviour"]})'
        )
        if seg.get('note'):
            lines.append(f'      {seg["note"]}')
        if 'waypoint' in seg:
            w = seg['waypoint']
            lines.append(f'      waypoint {w["position"]} m, {w["orientation_deg"]} deg')
        if 'signal' in seg:
            g = seg['signal']
            levels = g['levels']
            if len(levels) > PRBS_COMPACT:
                marks = ''.join('+' if v > 0 else '-' if v < 0 else '0' for v in levels)
                lines.append(
                    f'      {g["axis"]} {g["kind"]}: {len(levels)} levels of ±{max(abs(v) for v in levels):g}, '
                    f'{g["hold_s"]:g} s each: {marks}'
                )
            else:
                lines.append(f'      {g["axis"]} levels {levels}, {g["hold_s"]:g} s each')
        if 'trim' in seg:
            lines.append(f'      trim {seg["trim"]}')
        lines += [f'      $ {c}' for c in seg['commands']]
    lines += ['', 'Stop the recording (Ctrl-C) after the last segment, then: python -m bag_tools identify BAG ...', '']
    return '\n'.join(lines)
