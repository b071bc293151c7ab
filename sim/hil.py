"""Hardware-in-the-loop: the control process, unchanged, with its drivers on real ports; the simulator speaks the
devices' protocols on the other end, in wall time.

Two sides, as on the bench:
- the control process (:class:`ControlProcess`): proc_control.node.ControlNode on a WallClock bus spun by
  ``Executor.spin`` in its own thread, with the drivers of ``drivers``: a SerialReader per serial device (VN-100,
  ISD4000 and the RS-485 line of the thruster board, opened with pyserial), a UdpReader for the PathFinder's
  PD4/PD5 (or a SerialReader), the DVL's TCP command port, SensorDriver turning frames into bus messages and
  the real thruster provider (drivers.thrusters.ThrusterProvider, as ``python -m drivers thrusters`` runs it)
  turning ``thruster_pwm`` into RS-485 frames, with its neutral frame when the control process closes. It
  configures its devices as a driver does at start: the VN-100's output ($VNWRG, each reply awaited and the
  register read back with $VNRRG, a $VNERR is an error) and SONIA's PathFinder script.
- the simulator (:class:`HilRig`): the plant (sim.loop.PlantLoop: same plant, disturbances and seeds as
  ``sim run``) stepped every 1/rates.plant s of wall time in its own thread, driven by the thrust the emulated
  thruster board decodes from the RS-485 frames (T-200 tables); the device emulators of sim.emulators write the
  plant's sensor values (sim.sensors' physics and sim.noise's noise) to pseudo-terminals (os.openpty, reached by
  the drivers under udev-style names IMU, DEPTH, DVL, RS485 in a temporary folder) and UDP on 127.0.0.1, through
  a FaultInjector per device. An unplugged serial device disappears (the link is removed and its terminal
  closed: the driver sees a disconnect and reopens the name until it is back); an unplugged UDP device is silent.
  The true state goes on the control process's bus (``sim_truth``), and the scenario's events as the runner
  sends them (sim.runner.schedule_events), so that the bag, the metrics (sim.metrics) and the plots (sim.report)
  are those of ``sim run``.

Mixed set-ups: a device given by path (``HilOptions.imu_port`` etc.) is a real one: the driver opens it and
nothing is emulated for it. With a real thruster board the plant takes the node's ``thruster_pwm`` messages
through the same T-200 conversion.

Times: the bus carries wall-clock (epoch) stamps, as a live run; the metrics and plots are on the run's own time
(seconds since the plant started), like ``sim run``'s.
"""

from __future__ import annotations

import functools
import logging
import math
import queue
import shutil
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers import pathfinder as pf
from drivers import vn100
from drivers.adapters import SensorDriver
from drivers.depth import DepthDecoder, encode_isdpt
from drivers.devices import DEVICES
from drivers.framing import DriverError
from drivers.links import DVL_HOST, SerialReader, TcpCommander, UdpReader
from drivers.pathfinder import PathfinderDecoder
from drivers.rs485 import Rs485Ids
from drivers.thrusters import ThrusterProvider
from drivers.vn100 import Vn100Decoder, VnError, VnReply
from proc_control.actuation import T200
from proc_control.config import VehicleConfig
from proc_control.estimation import dvl_rotation
from proc_control.messages import Bus, Executor, TopicMap, WallClock, default_types
from proc_control.messages.bus import Envelope, Subscription
from proc_control.model import VehicleModel
from proc_control.model.quaternion import ArrayLike
from proc_control.model.state import QUATERNION
from proc_control.node import ControlNode, NodeStatus
from sim.emulators import (
    EmulatorError,
    FaultInjector,
    Faults,
    PathfinderCommandServer,
    PathfinderEmulator,
    PluggedDevice,
    ThrusterBoardEmulator,
    UdpSender,
    Vn100Emulator,
    ypr_deg,
)
from sim.loop import PlantLoop, effects_rng
from sim.metrics import Limits, LogCollector, RunLog, check_acceptance, compute_metrics
from sim.runner import at, scenario_problem, schedule_events, topic_map
from sim.scenario import Scenario, align_target
from sim.segments import segment_report
from sim.sensors import SensorImperfections, depth_value, dvl_values, imu_values
from sim.truth import initial_state

if TYPE_CHECKING:
    from bag_tools.writer import BagRecorder  # imported by _build only when a bag is recorded

LOG = logging.getLogger('sim.hil')
FAULT_DEVICES = ('imu', 'dvl', 'depth', 'thrusters')
DEVICE_NAMES = {'imu': 'IMU', 'depth': 'DEPTH', 'dvl': 'DVL', 'thrusters': 'RS485'}  # as SONIA's udev rules
IMU_FORMATS = ('binary', 'ascii')
#: binary output 1 as the driver configures it: common group, quaternion (bit 4), angular rate (5), accel (8)
BINARY_MASKS = {'common': 1 << 4 | 1 << 5 | 1 << 8}
ASCII_OUTPUT = 'VNQMR'  # what SONIA's provider_imu parses
REPLY_TIMEOUT = 1.0  # s the driver waits for each VN-100 reply
SETTLE_S = 0.3  # s between the devices' configuration and the plant's start (the first frames reach the node)


class HilError(RuntimeError):
    """The set-up failed (a port, a device refusing its configuration) or the run did not complete (named)."""


@dataclass(frozen=True)
class HilOptions:
    """How the bench is wired and what goes wrong on it."""

    imu_format: str = 'binary'  # 'binary' (output register 75) or 'ascii' ($VNQMR)
    imu_rate: int = 200  # Hz: ASCII one of ADOF_RATES; binary 800 / divisor
    imu_baud: int = 115200
    dvl_link: str = 'udp'  # 'udp' (PD on UDP, commands on TCP, 127.0.0.1) or 'serial'
    dvl_format: int = 5  # PD4 or PD5
    dvl_rate: float | None = None  # Hz, ensembles per second (default: the scenario's rates.dvl)
    imu_port: str | None = None  # real devices (paths); None = emulated
    dvl_port: str | None = None  # a real DVL on a serial port
    dvl_udp: tuple[str, int] | None = None  # a real DVL on Ethernet: where its PD4/PD5 datagrams arrive
    dvl_tcp: tuple[str, int] | None = None  # ... and its command port (None: it is configured already)
    dvl_sender: str | None = None  # ... the only host its datagrams are taken from (default: dvl_tcp's, else DVL_HOST)
    depth_port: str | None = None
    thruster_port: str | None = None
    faults: Mapping[str, Faults] = field(default_factory=dict)
    kill_at: float | None = None  # s after the start: the kill switch is pressed (data false)
    seed: int = 0  # fault injection's random generator

    def __post_init__(self) -> None:
        if self.imu_format not in IMU_FORMATS:
            raise HilError(f'imu_format must be one of {IMU_FORMATS}, got {self.imu_format!r}')
        if self.imu_format == 'ascii' and self.imu_rate not in vn100.ADOF_RATES:
            raise HilError(f'ASCII output rate {self.imu_rate} Hz is not one of {vn100.ADOF_RATES}')
        if self.imu_format == 'binary' and (self.imu_rate <= 0 or vn100.BINARY_RATE_HZ % self.imu_rate):
            raise HilError(f'binary output rate {self.imu_rate} Hz must divide {vn100.BINARY_RATE_HZ} Hz')
        if self.imu_baud not in vn100.BAUD_RATES:
            raise HilError(f'IMU baud {self.imu_baud} is not one of {vn100.BAUD_RATES}')
        if self.dvl_link not in ('udp', 'serial'):
            raise HilError(f"dvl_link must be 'udp' or 'serial', got {self.dvl_link!r}")
        if self.dvl_rate is not None and not (math.isfinite(self.dvl_rate) and self.dvl_rate > 0):
            raise HilError(f'dvl_rate must be a positive number of Hz, got {self.dvl_rate!r}')
        if self.dvl_format not in (4, 5):
            raise HilError(f'dvl_format must be 4 or 5, got {self.dvl_format!r}')
        unknown = set(self.faults) - set(FAULT_DEVICES)
        if unknown:
            raise HilError(f'faults for unknown devices {sorted(unknown)} (devices: {", ".join(FAULT_DEVICES)})')
        if 'thrusters' in self.faults and self.faults['thrusters'].drift:
            raise HilError('clock drift applies to the sensors (imu, dvl, depth), not to the thruster board')
        if self.dvl_port is not None and self.dvl_udp is not None:
            raise HilError('a real DVL is either on a serial port (dvl_port) or on UDP (dvl_udp), not both')
        if self.dvl_tcp is not None and self.dvl_udp is None:
            raise HilError('dvl_tcp (the real DVL command port) goes with dvl_udp')
        if self.kill_at is not None and not (math.isfinite(self.kill_at) and self.kill_at >= 0):
            raise HilError(f'kill_at must be >= 0 s, got {self.kill_at!r}')

    @property
    def real_dvl(self) -> bool:
        return self.dvl_port is not None or self.dvl_udp is not None


def vn100_setup(fmt: str, rate: int) -> list[bytes]:
    """The commands the driver sends to put the VN-100 on its output: pause, output type and rate, resume."""
    if fmt == 'binary':
        out = [vn100.set_async_type(0), vn100.set_binary_output(1, 1, vn100.BINARY_RATE_HZ // rate, BINARY_MASKS)]
    else:
        out = [vn100.set_async_type(ASCII_OUTPUT), vn100.set_async_rate(rate)]
    return [vn100.async_pause(), *out, vn100.async_resume()]


def _norm(values: tuple[str, ...]) -> list[str]:
    """Register values compared as the sensor may print them (hex case, leading zeros)."""
    return [v.strip().upper().lstrip('0') or '0' for v in values]


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {'p50': None, 'p99': None, 'max': None}
    a = np.asarray(values, dtype=float)
    return {k: round(float(v), 3) for k, v in (('p50', np.percentile(a, 50)), ('p99', np.percentile(a, 99)),
                                                ('max', a.max()))}  # fmt: skip


# -- the control process ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Ports:
    """Where the control process's drivers find their devices."""

    imu: str
    depth: str
    rs485: str
    imu_baud: int = 115200
    dvl_udp: tuple[str, int] | None = None  # bind address for PD4/PD5 datagrams
    dvl_tcp: tuple[str, int] | None = None  # the DVL's command port
    dvl_serial: str | None = None
    dvl_sender: str | None = DVL_HOST  # the only source whose UDP datagrams are decoded (None: any)


class ControlProcess:
    """ControlNode + drivers on a WallClock bus (see the module docstring). ``start()`` spins it in a thread."""

    def __init__(self, cfg: VehicleConfig, topics: TopicMap, ports: Ports, types: Any = None) -> None:
        self.cfg = cfg
        self.topics = topics
        self.types = types or default_types()
        self.bus = bus = Bus(self.types, WallClock())
        self.node = ControlNode(cfg, bus, topics)
        self.readers: dict[str, Any] = {}
        self.drivers: dict[str, SensorDriver] = {}
        self.imu_replies: queue.Queue[Any] = queue.Queue()
        self.dvl_commands: TcpCommander | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=Executor(bus).spin, args=(self._stop,), name='hil-control', daemon=True)
        try:
            for key, device in (('imu', 'vn100'), ('dvl', 'pathfinder'), ('depth', 'depth')):
                spec = topics[key]
                # the vehicle's plausibility limits, as `drivers stream --vehicle` and the node apply them
                build = DEVICES[device].build
                assert build is not None  # the three sensor devices have a message builder
                self.drivers[key] = SensorDriver(bus, spec.name, spec.typename, build, limits=cfg.limits)
            imu = self.drivers['imu']

            def on_imu(item: Any) -> None:
                if isinstance(item, (VnReply, VnError)):
                    self.imu_replies.put(item)
                imu.handle(item)

            # A live link refuses the unchecked *XX form: the sensor never sends it, a corrupted byte can make it.
            self.readers['imu'] = SerialReader(ports.imu, Vn100Decoder(accept_unchecked=False), on_imu, ports.imu_baud)
            dvl = self.drivers['dvl'].handle
            if ports.dvl_serial is not None:
                self.readers['dvl'] = SerialReader(ports.dvl_serial, PathfinderDecoder(), dvl)
            else:
                self.readers['dvl'] = UdpReader(
                    ports.dvl_udp or ('127.0.0.1', 0), PathfinderDecoder(), dvl, sender=ports.dvl_sender
                )
                if ports.dvl_tcp is not None:
                    self.dvl_commands = TcpCommander(ports.dvl_tcp)
            self.readers['depth'] = SerialReader(ports.depth, DepthDecoder(), self.drivers['depth'].handle)
            # The real thruster provider (python -m drivers thrusters), neutral frame on close included.
            self.thrusters = ThrusterProvider(bus, cfg, topics, ports.rs485)
            self.readers['thrusters'] = self.thrusters.reader
        except DriverError as exc:
            self.close()
            raise HilError(f'control process: {exc}') from None

    @property
    def dvl_address(self) -> tuple[str, int] | None:
        reader = self.readers.get('dvl')
        return reader.address if isinstance(reader, UdpReader) else None

    def start_links(self) -> None:
        for reader in self.readers.values():
            reader.start()

    def wait_connected(self, timeout: float = 2.0) -> None:
        deadline = time.monotonic() + timeout
        for name, reader in self.readers.items():
            if not reader.connected.wait(max(0.0, deadline - time.monotonic())):
                raise HilError(f'control process: the {name} port did not open within {timeout} s')

    def configure_imu(self, fmt: str, rate: int) -> list[str]:
        """Send the VN-100 set-up, each command answered before the next, and read every written register back
        ($VNRRG) to check it holds the values written; returns the replies' kinds, in order."""
        done = []
        for cmd in vn100_setup(fmt, rate):
            reply = self._imu_command(cmd)
            done.append(reply.kind)
            if reply.kind == 'VNWRG':
                written = vn100.parse_ascii(cmd)
                # a VNWRG sentence parses as a reply with its register (parse_ascii refuses one without)
                assert isinstance(written, VnReply) and written.register is not None
                back = self._imu_command(vn100.read_register(written.register))
                done.append(back.kind)
                if back.register != written.register or _norm(back.values) != _norm(written.values):
                    raise HilError(
                        f'VN-100 register {written.register} reads back {list(back.values)}, '
                        f'written {list(written.values)}'
                    )
        return done

    def _imu_command(self, cmd: bytes) -> VnReply:
        if not self.readers['imu'].write(cmd):
            raise HilError(f'VN-100: cannot write {cmd!r}')
        deadline = time.monotonic() + REPLY_TIMEOUT
        while True:
            try:
                reply = self.imu_replies.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise HilError(f'VN-100: no reply to {cmd.strip()!r} within {REPLY_TIMEOUT} s') from None
            if isinstance(reply, VnError):
                raise HilError(f'VN-100 refused {cmd.strip().decode()}: error {reply.code} ({reply.message})')
            if reply.kind == cmd[1:6].decode():
                return reply

    def configure_dvl(self, pd: int) -> int:
        """SONIA's PathFinder script (ending with CS: start pinging); returns how many commands were sent."""
        script = pf.config_script(pd)
        if self.dvl_commands is not None:
            return self.dvl_commands.send_script(script, reply_wait=0.2)
        reader = self.readers['dvl']
        if isinstance(reader, SerialReader):
            return sum(reader.write(c) for c in script)
        return 0

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)

    def close(self) -> None:
        """Stop the control loop, then the provider (its neutral frame), then the other links."""
        self.stop()
        provider = getattr(self, 'thrusters', None)
        if provider is not None and provider.neutral_sent is None:
            if provider.reader.running:
                provider.close()
            else:  # never started: nothing was commanded, nothing to neutralise
                provider.bridge.subscription.close()
        for name, reader in self.readers.items():
            if name == 'thrusters':
                continue
            if reader.running:
                reader.close()
            elif isinstance(reader, UdpReader):
                reader.sock.close()
        if self.dvl_commands is not None:
            self.dvl_commands.close()
        self.node.close()

    def driver_stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, reader in self.readers.items():
            s = reader.stats()
            d = self.drivers.get(name)
            if d is not None:
                s.update(published=d.published, skipped=d.skipped, rejected=d.rejected)
            out[name] = s
        b = self.thrusters.bridge
        out['thrusters'].update(sent=b.sent, failed=b.failed, clipped=b.clipped, refused=b.refused)
        return out


# -- the simulator side -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HilResult:
    """Outcome of a hardware-in-the-loop run: metrics, the log, the bag and the PWM the board applied."""

    scenario: Scenario
    metrics: dict[str, Any]
    log: RunLog  # times since the plant's start
    bag: Path | None
    board_history: tuple[tuple[float, tuple[int, ...]], ...]  # (t since start, pwm) applied by the board


def _shift(log: RunLog, t0: float) -> RunLog:
    return replace(log, **{name: getattr(log, name) - t0 for name in log.__dataclass_fields__ if name.startswith('t_')})


class _Device:
    """One emulated sensor: its link, its fault injector, its output timers' counts."""

    def __init__(self, name: str, link: Any, faults: Faults, rng: np.random.Generator) -> None:
        self.name = name
        self.link = link
        self.injector = FaultInjector(faults, rng)
        self.frames = 0

    def send(self, rel: float, frame: bytes, delay: float = 0.0) -> None:
        self.frames += 1
        self.injector.push(rel, frame, delay)
        self.flush(rel)

    def flush(self, rel: float) -> None:
        for chunk in self.injector.ready(rel):
            self.link.write(chunk)

    def stats(self) -> dict[str, Any]:
        return {
            'frames': self.frames,
            'written_bytes': self.link.written,
            'overflow_bytes': self.link.overflow_bytes,
            'faults': self.injector.counts.to_dict(),
        }


class HilRig:
    """Builds the bench (ports, emulators, control process); ``run()`` runs the scenario in wall time. Use once."""

    def __init__(
        self, cfg: VehicleConfig, scenario: Scenario, options: HilOptions | None = None, bag_path: Path | None = None
    ) -> None:
        self.cfg = cfg
        self.options = opts = options or HilOptions()
        problem = scenario_problem(cfg, scenario)
        if problem:
            raise HilError(problem)
        # The sensor noise's gyro walk step follows the IMU's actual rate; the DVL pings at its own.
        dvl_rate = scenario.rates.dvl if opts.dvl_rate is None else float(opts.dvl_rate)
        self.scenario = scenario = replace(
            scenario, rates=replace(scenario.rates, imu=float(opts.imu_rate), dvl=dvl_rate)
        )
        self.types = default_types()
        self.topics = topic_map(cfg)
        self.bag_path = bag_path
        self.model = VehicleModel.from_physics(cfg.physics)
        self.loop: PlantLoop | None = None  # built with the control process's bus (the truth goes there)
        self.dt = 1.0 / scenario.rates.plant
        self.t200 = T200.from_power(cfg.power)
        self.board = ThrusterBoardEmulator(
            self.t200, Rs485Ids.from_types(self.types), cfg.n_thrusters, slave=cfg.power.rs485_slave
        )
        self._r_dvl = dvl_rotation(cfg)
        self._depth_pose = np.array(cfg.physics.depth_pose, dtype=float)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(opts.seed).spawn(len(FAULT_DEVICES))]
        self._rng = dict(zip(FAULT_DEVICES, rngs, strict=True))
        self._closers: list[Any] = []
        self.devices: dict[str, _Device] = {}
        self.vn: Vn100Emulator | None = None
        self.dvl: PathfinderEmulator | None = None
        self._ptys: dict[str, PluggedDevice] = {}
        self._dev_dir: str | None = None
        self.t0 = math.inf  # wall time of the plant's start (set by run)
        self._status_steps: dict[int, int] = {}
        self._late: list[float] = []
        self._ticks = 0
        self._status: list[tuple[float, int]] = []
        self._counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._output_timers: dict[str, Any] = {}
        self._outputs: list[tuple[str, float]] = []
        self._pwm_sub: Subscription | None = None
        self._sim_stop = threading.Event()
        self._sim_thread = threading.Thread(target=self._spin_sim, name='hil-sim', daemon=True)
        self._sim_error: BaseException | None = None
        self.close_pwm: list[int] | None = None  # the board's last PWM after the control process closed
        self.recorder: BagRecorder | None = None
        try:
            self._build()
        except BaseException:
            self._close_all(abort=True)
            raise

    # -- construction -------------------------------------------------------------------------------------------
    def _pty(self, name: str) -> PluggedDevice:
        """An emulated serial device under SONIA's udev-style name in the bench's folder (IMU, DEPTH, DVL, RS485)."""
        if self._dev_dir is None:
            self._dev_dir = tempfile.mkdtemp(prefix='sonia-hil-')
            self._closers.append(lambda: shutil.rmtree(self._dev_dir, ignore_errors=True))
        p = self._ptys[name] = PluggedDevice(Path(self._dev_dir) / DEVICE_NAMES[name])
        self._closers.append(p.close)
        return p

    def _close_control(self) -> None:
        """Close the control process (its thruster provider sends the neutral frame), then read what reached the
        emulated board's line after the run: the report shows the PWM the board was left at."""
        self.control.close()
        port = self._ptys.get('thrusters')
        if port is None or not port.plugged:
            return
        after = ThrusterBoardEmulator(
            self.t200, Rs485Ids.from_types(self.types), self.cfg.n_thrusters, slave=self.cfg.power.rs485_slave
        )
        after.feed(0.0, port.read())
        self.close_pwm = list(after.pwm) if after.counts.pwm_frames else None

    def _faults(self, name: str) -> Faults:
        return self.options.faults.get(name, Faults())

    def _build(self) -> None:
        opts, cfg = self.options, self.cfg
        imu_path = opts.imu_port or self._pty('imu').path
        depth_path = opts.depth_port or self._pty('depth').path
        rs485_path = opts.thruster_port or self._pty('thrusters').path
        dvl_serial, dvl_tcp = opts.dvl_port, opts.dvl_tcp
        self.dvl_server: PathfinderCommandServer | None = None
        if not opts.real_dvl:
            self.dvl = PathfinderEmulator(opts.dvl_format)
            if opts.dvl_link == 'serial':
                dvl_serial = self._pty('dvl').path
            else:
                self.dvl_server = PathfinderCommandServer(self.dvl)
                self._closers.append(self.dvl_server.close)
                dvl_tcp = self.dvl_server.address
        ports = Ports(
            imu=imu_path,
            depth=depth_path,
            rs485=rs485_path,
            imu_baud=opts.imu_baud,
            dvl_udp=opts.dvl_udp,
            dvl_tcp=dvl_tcp,
            dvl_serial=dvl_serial,
            # the emulator sends from loopback; a real DVL from its command host, else SONIA's address
            dvl_sender='127.0.0.1' if not opts.real_dvl else opts.dvl_sender or (opts.dvl_tcp or (DVL_HOST,))[0],
        )
        self.control = control = ControlProcess(cfg, self.topics, ports, self.types)
        self._closers.append(self._close_control)
        bus = control.bus
        self.collector = LogCollector(self.topics)
        if self.bag_path is not None:
            from bag_tools.writer import BagRecorder

            self.recorder = BagRecorder(self.bag_path, self.types, latched=[s.name for s in self.topics if s.latched])
        bus.add_tap(self._tap)
        self.loop = PlantLoop(cfg, self.scenario, bus, self.topics, emit_sensors=False, thrust_from_pwm=True)
        self.plant, self.noise = self.loop.plant, self.loop.noise
        effects = self.scenario.plant.sensors  # as sim run's sensors do, before the emulators encode the values
        self.imperfections = SensorImperfections(effects, effects_rng(self.scenario)) if effects.active else None
        self._gyro_t: float | None = None
        if opts.imu_port is None:
            self.vn = Vn100Emulator(baud=opts.imu_baud)
            self.devices['imu'] = _Device('imu', self._ptys['imu'], self._faults('imu'), self._rng['imu'])
        if self.dvl is not None:
            link: PluggedDevice | UdpSender
            if 'dvl' in self._ptys:
                link = self._ptys['dvl']
            else:
                address = control.dvl_address
                assert address is not None  # an emulated DVL off a pty sends UDP: the control side has a UdpReader
                link = UdpSender(address)
                self._closers.append(link.close)
            self.devices['dvl'] = _Device('dvl', link, self._faults('dvl'), self._rng['dvl'])
        if opts.depth_port is None:
            self.devices['depth'] = _Device('depth', self._ptys['depth'], self._faults('depth'), self._rng['depth'])
        self._board_faults = FaultInjector(self._faults('thrusters'), self._rng['thrusters'])
        if opts.thruster_port is not None:
            spec = self.topics['thruster_pwm']
            self._pwm_sub = bus.subscribe(spec.name, spec.typename, None, queue_size=None)
        # The simulator's own clock and thread (its timers never wait for the control process's).
        self.sim_bus = Bus(self.types, WallClock())

    def _tap(self, env: Envelope) -> None:
        # Taps run in the publisher's thread (drivers' readers, the control loop, the simulator): one at a time.
        with self._lock:
            if env.t >= self.t0:
                self._counts[env.topic] = self._counts.get(env.topic, 0) + 1
            self.collector.add(env)
            if self.recorder is not None:
                self.recorder.record(env)

    # -- simulator thread ---------------------------------------------------------------------------------------
    def _spin_sim(self) -> None:
        try:
            Executor(self.sim_bus).spin(self._sim_stop, max_wait=0.005)
        except BaseException as exc:  # reported by run(): a dead simulator must not look like a quiet vehicle
            self._sim_error = exc
            self._sim_stop.set()

    def _rel(self, t: float) -> float:
        """Seconds since the plant's start; -1 before it."""
        return t - self.t0 if t >= self.t0 else -1.0

    def _service(self, t: float) -> None:
        """Commands from the drivers to the emulated devices, the RS-485 frames to the board, and the serial
        devices unplugged (their port disappears) or plugged back as their fault windows say."""
        rel = self._rel(t)
        for name, port in self._ptys.items():
            injector = self.devices[name].injector if name in self.devices else self._board_faults
            if injector.unplugged(rel) == port.plugged:
                if port.plugged:
                    port.unplug()
                else:
                    port.plug()
        if self.vn is not None:
            data = self._ptys['imu'].read()
            if data:
                self._ptys['imu'].write(self.vn.receive(data))
        if self.dvl is not None and 'dvl' in self._ptys:
            data = self._ptys['dvl'].read()
            if data:
                self._ptys['dvl'].write(self.dvl.receive(data))
        if 'thrusters' in self._ptys:
            data = self._ptys['thrusters'].read()
            if data:
                self._board_faults.push(max(rel, 0.0), data)
            for chunk in self._board_faults.ready(max(rel, 0.0)):
                self.board.feed(rel, chunk)
        elif self._pwm_sub is not None:
            for env in self._pwm_sub.take():
                self.board.apply(rel, [int(v) for v in env.msg.data])
        for dev in self.devices.values():
            dev.flush(max(rel, 0.0))
        outputs = self.vn.outputs() if self.vn is not None else []
        if outputs != self._outputs:
            self._retime_imu(outputs)

    def _tick(self, t: float) -> None:
        self._service(t)
        if t < self.t0:
            return
        self._late.append(1e3 * (time.time() - t))
        self._ticks += 1
        assert self.loop is not None
        self.loop.tick(t, self.board.thrust)

    def _retime_imu(self, outputs: list[tuple[str, float]]) -> None:
        """(Re)create one timer per active VN-100 output (the driver may change them at any time)."""
        for timer in self._output_timers.values():
            timer.cancel()
        self._output_timers.clear()
        self._outputs = outputs
        drift = 1.0 + self._faults('imu').drift
        for name, hz in outputs:
            if hz > 0:
                self._output_timers[name] = self.sim_bus.clock.add_timer(
                    drift / hz, functools.partial(self._emit_imu, output=name)
                )

    def _emit_imu(self, t: float, output: str) -> None:
        assert self.vn is not None
        assert self.loop is not None
        omega: ArrayLike  # as SensorImperfections.gyro types it (an array here)
        q, omega, accel = imu_values(self.loop.x, self.loop.x_prev, self.dt, self.cfg.physics.g)
        if self.noise is not None:
            q, omega, accel = self.noise.imu(q, omega, accel)
        fx, delay = self.imperfections, 0.0
        if fx is not None:
            omega = fx.gyro(omega, 0.0 if self._gyro_t is None else t - self._gyro_t)
            self._gyro_t, delay = t, fx.latency('imu')
        try:
            frame = self.vn.frame(output, q, omega, accel, time_ns=round(max(self._rel(t), 0.0) * 1e9))
        except EmulatorError:  # the output was switched off since the timer fired
            return
        self.devices['imu'].send(max(self._rel(t), 0.0), frame, delay)

    def _emit_dvl(self, t: float) -> None:
        assert self.dvl is not None
        if not self.dvl.pinging:
            return
        assert self.loop is not None
        x = self.loop.x
        v = dvl_values(x, self._r_dvl)
        if self.noise is not None:
            v = self.noise.dvl(v)
        fx, delay = self.imperfections, 0.0
        if fx is not None:
            v, delay = fx.dvl(v), fx.latency('dvl')
            if fx.dvl_dropped():
                return
        frame = self.dvl.frame(v, float(x[2]), ypr_deg(x[QUATERNION]))
        self.devices['dvl'].send(max(self._rel(t), 0.0), frame, delay)

    def _emit_depth(self, t: float) -> None:
        assert self.loop is not None
        d = depth_value(self.loop.x, self._depth_pose)
        if self.noise is not None:
            d = self.noise.depth(d)
        fx, delay = self.imperfections, 0.0
        if fx is not None:
            d, delay = fx.depth(d), fx.latency('depth')
        self.devices['depth'].send(max(self._rel(t), 0.0), encode_isdpt(d), delay)

    def _record_status(self, t: float) -> None:
        status = int(self.control.node.status)
        if not self._status or self._status[-1][1] != status:
            self._status.append((t - self.t0, status))
        self._status_steps[status] = self._status_steps.get(status, 0) + 1

    # -- the run ------------------------------------------------------------------------------------------------
    def run(self, duration: float | None = None) -> HilResult:
        """Configure the devices, run the scenario for ``duration`` s of wall time (default: the scenario's)."""
        s, opts = self.scenario, self.options
        duration = s.duration if duration is None else float(duration)
        if not (math.isfinite(duration) and duration > 0):
            raise HilError(f'duration must be a positive number of seconds, got {duration!r}')
        control, clock = self.control, self.sim_bus.clock
        setup: dict[str, Any] = {}
        wall0 = time.perf_counter()
        try:
            clock.add_timer(self.dt, self._tick)
            rates = s.rates
            if 'dvl' in self.devices:
                clock.add_timer((1.0 + self._faults('dvl').drift) / rates.dvl, self._emit_dvl)
            if 'depth' in self.devices:
                clock.add_timer((1.0 + self._faults('depth').drift) / rates.depth, self._emit_depth)
            self._sim_thread.start()
            control.start_links()
            control.wait_connected()
            setup['imu_replies'] = control.configure_imu(opts.imu_format, opts.imu_rate)
            setup['dvl_commands_sent'] = control.configure_dvl(opts.dvl_format)
            setup['imu_outputs'] = [list(o) for o in self.vn.outputs()] if self.vn else None
            setup['imu_link_load'] = round(self.vn.link_load(), 3) if self.vn else None
            setup['dvl_format'] = f'PD{self.dvl.pd}' if self.dvl else None
            # Every timer of the control clock is registered before its executor runs (the heap is not shared).
            cclock = control.bus.clock
            self.t0 = t0 = cclock.now() + SETTLE_S
            assert self.loop is not None  # built with the control process, by __init__
            events = schedule_events(control.bus, self.topics, self.cfg, s, initial_state(s, self.loop.model), t0)
            events.append(cclock.add_timer(self.cfg.mpc.ts, self._record_status, start=t0))
            kill_t = None
            if opts.kill_at is not None:
                kill_t = t0 + opts.kill_at
                spec = self.topics['kill_switch']
                kill = control.bus.advertise(spec.name, spec.typename, latched=True)
                killed = self.types.new('std_msgs/Bool', data=False)
                events.append(at(cclock, kill_t, lambda _t: kill.publish(killed)))
            control.start()
            end = t0 + duration
            while time.time() < end:
                if self._sim_stop.wait(min(0.05, max(0.0, end - time.time()))):
                    break
            if self._sim_error is not None:
                raise HilError(f'simulator stopped: {self._sim_error}') from self._sim_error
            wall = time.time() - t0
        except BaseException:
            self._close_all(abort=True)
            raise
        self._sim_stop.set()
        self._sim_thread.join(5.0)
        control.stop()
        drivers = control.driver_stats()
        health = control.node.health()
        bag = self._close_all()
        log = _shift(self.collector.log(), t0)
        metrics = compute_metrics(
            log,
            Limits.from_mpc(self.cfg.mpc),
            s.name,
            duration,
            gate=s.gate,
            reference_lead_s=self.cfg.mpc.ts,
            realtime_factor=duration / wall if wall > 0 else None,
            target=align_target(s),
        )
        metrics.update(vehicle=self.cfg.source, seed=s.seed, disturbances=s.disturbances_enabled)
        metrics['wall_s'] = round(time.perf_counter() - wall0, 3)
        if s.segments and s.safety is not None:  # a scripted scenario: each segment's extremes against its limits
            metrics.update(segment_report(s.segments, s.safety, log.t_truth, log.x_truth))
        if s.acceptance:
            checks = check_acceptance(metrics, s.acceptance)
            metrics['acceptance'] = checks
            metrics['accepted'] = all(c['passed'] for c in checks.values())
        metrics['hil'] = self._report(setup, drivers, health, duration, kill_t)
        history = tuple(self.board.history)
        return HilResult(s, metrics, log, bag, history)

    def _report(
        self,
        setup: dict[str, Any],
        drivers: dict[str, Any],
        health: dict[str, Any],
        duration: float,
        kill_t: float | None,
    ) -> dict[str, Any]:
        topics, counts = self.topics, self._counts

        def rate(key: str) -> float:
            return round(counts.get(topics.name(key), 0) / duration, 2)

        emulators = {name: dev.stats() for name, dev in self.devices.items()}
        if self.vn is not None:
            emulators['imu'].update(commands=self.vn.commands, errors=dict(self.vn.errors))
        if self.dvl is not None:
            emulators['dvl'].update(commands=len(self.dvl.commands), pinging=self.dvl.pinging)
        board_stats = self.board.stats()
        board_stats['faults'] = self._board_faults.counts.to_dict()
        # With a real board the plant's thrust comes from the node's thruster_pwm messages (same T-200 tables).
        board_stats['source'] = 'thruster_pwm messages' if self.options.thruster_port else 'rs485 bytes'
        emulators['thrusters'] = board_stats
        history = self.board.history
        neutral = int(self.cfg.power.pwm_neutral)
        out: dict[str, Any] = {
            'setup': setup,
            'faults': {
                k: {**v.__dict__, 'unplug': [list(w) for w in v.unplug]} for k, v in self.options.faults.items()
            },
            # the scenario's plant.sensors, applied before the emulators encode the values (None: none given)
            'plant_sensors': None
            if self.imperfections is None
            else {'dvl_dropped': self.imperfections.dropped, 'dvl_outliers': self.imperfections.outliers},
            'rates_hz': {
                'plant': round(self._ticks / duration, 2),
                'control': rate('thrust_command'),
                'imu': rate('imu'),
                'dvl': rate('dvl'),
                'depth': rate('depth'),
                'thruster_board': round(sum(1 for t, _ in history if t >= 0) / duration, 2),
            },
            'plant_tick_late_ms': _stats(self._late),
            'drivers': drivers,
            'emulators': emulators,
            'controller': {
                'status_steps': {_status_name(k): v for k, v in sorted(self._status_steps.items())},
                'status_changes': [[round(t, 3), _status_name(st)] for t, st in self._status],
                'mode': health['mode'],
                'errors': health['errors'],
                'refusals': health['refusals'],
                'sensor_counters': health['sensor_counters'],
            },
            'board_last_pwm': list(self.board.pwm),
            'thruster_provider': {
                'neutral_sent': self.control.thrusters.neutral_sent,
                'board_pwm_after_close': self.close_pwm,
            },
        }
        if kill_t is not None:
            k_rel = kill_t - self.t0
            after = [(t, p) for t, p in history if t >= k_rel]
            first = next((i for i, (_, p) in enumerate(after) if all(v == neutral for v in p)), None)
            out['kill'] = {
                't': round(k_rel, 3),
                'board_neutral_after_s': None if first is None else round(after[first][0] - k_rel, 3),
                'frames_after': len(after),
                'neutral_frames_after': sum(all(v == neutral for v in p) for _, p in after),
            }
        return out

    def _close_all(self, abort: bool = False) -> Path | None:
        """Stop every thread, close every port and socket (reverse order of creation); finish or drop the bag."""
        self._sim_stop.set()
        if self._sim_thread.is_alive():
            self._sim_thread.join(5.0)
        for close in reversed(self._closers):
            try:
                close()
            except Exception:  # closing the rest matters more than one failure here
                LOG.exception('hil: error while closing')
        self._closers.clear()
        recorder, self.recorder = self.recorder, None
        if recorder is None:
            return None
        with self._lock:
            if abort:
                recorder.abort()
                return None
            return recorder.close()


def _status_name(status: int) -> str:
    return NodeStatus(status).name if status in NodeStatus._value2member_map_ else f'mpc_{status}'


def run_hil(
    cfg: VehicleConfig,
    scenario: Scenario,
    options: HilOptions | None = None,
    bag_path: Path | None = None,
    duration: float | None = None,
) -> HilResult:
    """Build the bench, run the scenario in wall time, return the metrics (with the HIL report under 'hil')."""
    return HilRig(cfg, scenario, options, bag_path).run(duration)
