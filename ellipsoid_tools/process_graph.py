"""
Start and stop the demo's nodes as separate OS processes (``ellipsoid-nav demo``, e2e test).

What ``ros2 launch`` would do, for machines without ``launch``: each node is its console script
from the same environment as this interpreter, started as
``<script> --ros-args -r __node:=<name> --params-file config/<node>.yaml -p use_sim_time:=true
-p key:=value ...``, with DDS kept on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
and one ``ROS_DOMAIN_ID`` for the whole graph. Stopping is the polite sequence: SIGINT to every
process (rclpy shuts down, the recorder closes its bag), then SIGTERM, then SIGKILL for whatever
is still alive after a grace period.

No rclpy import: this module only manages processes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import time
from typing import Any, IO, Mapping, Sequence

import yaml

# The repository root (the package is installed editable, so config/ sits next to it).
REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / 'config'

# node executable -> its parameter file in config/ (the same pairs as launch/demo.launch.py).
NODE_PARAMS_FILES: dict[str, str] = {
    'sim_world_node': 'sim_world.yaml',
    'perception_node': 'perception.yaml',
    'planner_node': 'planner.yaml',
    'bag_recorder': 'bag_recorder.yaml',
}
# perception_node's file when its input is a laser (the sim's lidar, a robot's LaserScan):
# tuned for surfaces seen from a moving sensor, and it reads /scan (use_scan: true). The demo
# and launch/demo.launch.py pick it in lidar sensing (ellipsoid_tools.demo_frames).
LIDAR_PERCEPTION_PARAMS_FILE = 'perception_lidar.yaml'

DOMAIN_ID_RANGE = (1, 101)   # ROS_DOMAIN_ID values we pick from (0 is everybody's default)


def find_executable(name: str) -> str:
    """
    Return the path of a console script, preferring this interpreter's ``bin/`` (the venv).

    :raises FileNotFoundError: when neither the venv nor ``PATH`` has it.
    """
    candidate = Path(sys.executable).parent / name
    if candidate.is_file() and os.access(candidate, os.X_OK):
        return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f'console script {name!r} not found next to {sys.executable} '
                                'nor on PATH (is the package installed? run make venv)')
    return found


def pick_domain_id(rng: random.Random | None = None) -> int:
    """Return a random ``ROS_DOMAIN_ID`` so parallel runs on one machine do not hear each other."""
    return (rng or random.Random()).randrange(*DOMAIN_ID_RANGE)


def ros_environment(domain_id: int | None = None,
                    base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the environment for every process of the graph.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is forced to ``LOCALHOST`` (DESIGN §2). The domain is, in
    order: ``domain_id``, an already set ``ROS_DOMAIN_ID``, a random one.
    """
    env = dict(os.environ if base is None else base)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    elif not env.get('ROS_DOMAIN_ID', '').strip().isdigit():
        env['ROS_DOMAIN_ID'] = str(pick_domain_id())
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


def format_param_value(value: Any) -> str:
    """
    Format a value for ``-p name:=value`` (ROS parses the text as YAML).

    Strings that YAML would read as something else (``'1.0'``, ``'true'``) are quoted.
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_param_value(v) for v in value) + ']'
    text = str(value)
    try:
        parsed = yaml.safe_load(text)
    except yaml.YAMLError:
        parsed = None
    if parsed == text and ',' not in text:
        return text
    return "'" + text.replace("'", "''") + "'"


def node_command(executable: str, params_file: str | Path | None = None,
                 parameters: Mapping[str, Any] | None = None, use_sim_time: bool = True,
                 node_name: str | None = None) -> list[str]:
    """
    Return the argv that starts one node the way ``ros2 run`` would.

    :param executable: console script name (``perception_node``) or a path.
    :param params_file: YAML given with ``--params-file``; default ``config/<node>.yaml``.
    :param parameters: extra ``-p name:=value`` overrides (after the file, so they win).
    :param use_sim_time: pass ``-p use_sim_time:=true`` (the graph runs on the sim's /clock).
    :param node_name: remap the node name (``-r __node:=name``); default: the node's own.
    """
    program = executable if os.sep in executable else find_executable(executable)
    base_name = Path(executable).name
    if params_file is None and base_name in NODE_PARAMS_FILES:
        params_file = CONFIG_DIR / NODE_PARAMS_FILES[base_name]
    argv = [program, '--ros-args']
    if node_name:
        argv += ['-r', f'__node:={node_name}']
    if params_file is not None:
        argv += ['--params-file', str(params_file)]
    argv += ['-p', f'use_sim_time:={format_param_value(bool(use_sim_time))}']
    for name, value in (parameters or {}).items():
        argv += ['-p', f'{name}:={format_param_value(value)}']
    return argv


@dataclass
class NodeProcess:
    """One running node: its name, process and log file (stdout and stderr together)."""

    name: str
    argv: list[str]
    process: subprocess.Popen
    log_path: Path | None = None
    _log_stream: IO[bytes] | None = field(default=None, repr=False)

    @property
    def running(self) -> bool:
        """Tell whether the process has not exited yet."""
        return self.process.poll() is None

    @property
    def returncode(self) -> int | None:
        """Return the exit code, or None while running (negative = killed by that signal)."""
        return self.process.poll()

    def log_tail(self, n_lines: int = 20) -> str:
        """Return the last lines of the node's log (for error reports)."""
        if self.log_path is None or not self.log_path.exists():
            return ''
        lines = self.log_path.read_text(encoding='utf-8', errors='replace').splitlines()
        return '\n'.join(lines[-n_lines:])

    def close_log(self) -> None:
        """Close our handle of the log file (the process keeps its own)."""
        if self._log_stream is not None:
            self._log_stream.close()
            self._log_stream = None


def start_node(name: str, argv: Sequence[str], env: Mapping[str, str],
               log_dir: str | Path | None = None, cwd: str | Path | None = None) -> NodeProcess:
    """
    Start one node process in its own process group (so a terminal's Ctrl-C hits us first).

    :param log_dir: where ``<name>.log`` goes; None = inherit our stdout/stderr.
    """
    log_path = None
    stream = None
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        log_path = Path(log_dir) / f'{name}.log'
        stream = open(log_path, 'wb')  # noqa: SIM115 - closed by NodeProcess.close_log
    process = subprocess.Popen(list(argv), env=dict(env), cwd=str(cwd or REPO_ROOT),
                               stdout=stream, stderr=subprocess.STDOUT if stream else None,
                               stdin=subprocess.DEVNULL, start_new_session=True)
    return NodeProcess(name=name, argv=list(argv), process=process, log_path=log_path,
                       _log_stream=stream)


def _wait_all(processes: Sequence[NodeProcess], timeout_s: float) -> bool:
    """Wait until every process exited or the timeout passed; True when all exited."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(not p.running for p in processes):
            return True
        time.sleep(0.05)
    return all(not p.running for p in processes)


def _signal_all(processes: Sequence[NodeProcess], sig: signal.Signals) -> None:
    for proc in processes:
        if proc.running:
            try:
                proc.process.send_signal(sig)
            except ProcessLookupError:
                pass


def stop_processes(processes: Sequence[NodeProcess], grace_s: float = 5.0,
                   term_grace_s: float = 3.0) -> dict[str, int | None]:
    """
    Stop nodes politely: SIGINT, then SIGTERM after ``grace_s``, then SIGKILL.

    Only the processes given are signalled (by pid), never anything found by name.

    :returns: ``{name: returncode}`` (negative = ended by that signal).
    """
    _signal_all(processes, signal.SIGINT)
    if not _wait_all(processes, grace_s):
        _signal_all(processes, signal.SIGTERM)
        if not _wait_all(processes, term_grace_s):
            _signal_all(processes, signal.SIGKILL)
            _wait_all(processes, 2.0)
    codes = {}
    for proc in processes:
        try:
            proc.process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
        proc.close_log()
        codes[proc.name] = proc.returncode
    return codes


class ProcessGraph:
    """
    A set of node processes sharing one ROS environment; a context manager that stops them.

    >>> with ProcessGraph(log_dir='/tmp/logs') as graph:      # doctest: +SKIP
    ...     graph.start('perception_node')
    ...     graph.start('sim_world_node', parameters={'scenario': 'map-3'})
    """

    def __init__(self, domain_id: int | None = None, log_dir: str | Path | None = None,
                 use_sim_time: bool = True, grace_s: float = 5.0) -> None:
        self.env = ros_environment(domain_id)
        self.domain_id = int(self.env['ROS_DOMAIN_ID'])
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.use_sim_time = use_sim_time
        self.grace_s = grace_s
        self.processes: list[NodeProcess] = []
        self.exit_codes: dict[str, int | None] = {}

    def start(self, executable: str, parameters: Mapping[str, Any] | None = None,
              params_file: str | Path | None = None, name: str | None = None,
              use_sim_time: bool | None = None) -> NodeProcess:
        """
        Start one node (console script) with its config file and overrides.

        :param use_sim_time: override the graph's setting for this node (the recorder runs on
            the wall clock).
        """
        argv = node_command(executable, params_file=params_file, parameters=parameters,
                            use_sim_time=self.use_sim_time if use_sim_time is None
                            else use_sim_time)
        proc = start_node(name or Path(executable).name, argv, self.env, self.log_dir)
        self.processes.append(proc)
        return proc

    def dead(self) -> list[NodeProcess]:
        """Return the processes that exited already (a crash shows up before the timeout)."""
        return [p for p in self.processes if not p.running]

    def stop(self) -> dict[str, int | None]:
        """Stop every process (SIGINT → SIGTERM → SIGKILL); return their exit codes."""
        if self.processes:
            self.exit_codes.update(stop_processes(self.processes, self.grace_s))
        return self.exit_codes

    def __enter__(self) -> 'ProcessGraph':
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
