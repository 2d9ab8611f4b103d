"""``watercraft bench``: every part in one run, one JSON document and the tables.

The parts: the stages on one core (``stages``), the whole vision step on real water-set
frames (``real_frames``), the vision graph over DDS (``graph``), and benches of other
packages run as child processes that write JSON: the kill latency
(``watercraft_control.tools.kill_bench``), the shore link over an emulated two-host link
(``link_bench``: kill and cut latency; its soak runs on its own), the operator console
(``console_bench``: KILL in a browser to the wire, shore CPU) and the bag layer
(``watercraft_msgs_py.bag.bench``: flush and verification costs). Fewer trials with
``--quick``. Timings are printed, never asserted; the targets are 30 Hz at 640x480 with no
frame dropped and a median end-to-end latency of at most 50 ms.
"""

import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile

from watercraft_msgs_py.cli import CommandError
from watercraft_msgs_py.ros_env import apply_isolated_ros_env
from watercraft_msgs_py.ros_env import isolated_ros_env
from watercraft_vision.tools.bench.graph import graph_benchmark
from watercraft_vision.tools.bench.real_frames import real_frame_timings
from watercraft_vision.tools.bench.report import format_table
from watercraft_vision.tools.bench.stages import SIZES
from watercraft_vision.tools.bench.stages import stage_timings


def child_bench(module, args=(), timeout_s=900.0):
    """Run ``python -m module --json FILE args...`` in a child; its JSON, or why not."""
    with tempfile.TemporaryDirectory(prefix='watercraft_bench_') as tmp:
        path = Path(tmp) / 'figures.json'
        cmd = [sys.executable, '-m', module, '--json', str(path)] + [str(a) for a in args]
        try:
            proc = subprocess.run(cmd, env=isolated_ros_env(), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {'available': False, 'reason': f'{module} did not finish in {timeout_s} s'}
        if not path.exists():
            lines = ((proc.stdout or '') + (proc.stderr or '')).splitlines()
            return {'available': False,
                    'reason': f'{module} exited {proc.returncode}: ' + ' '.join(lines[-3:])}
        data = json.loads(path.read_text())
        data['available'] = True
        data['exit_status'] = proc.returncode
        return data


def kill_latency(trials=3, timeout_s=300.0):
    """``watercraft_control.tools.kill_bench`` in a child process; its JSON, or why not."""
    return child_bench('watercraft_control.tools.kill_bench', ['--trials', int(trials)],
                       timeout_s)


def run_bench(quick=False, graph=True, kill=True, sizes=SIZES, graph_frames=None,
              progress=None, link=True, console=True, bags=True):
    """Run the benchmark; return one JSON-serialisable dict (see the module docstring)."""
    result = {
        'machine': {'python': platform.python_version(), 'cpus': os.cpu_count(),
                    'platform': platform.platform()},
        'quick': bool(quick),
    }
    result['stages'] = stage_timings(sizes=sizes, n_scenes=1 if quick else 3,
                                     repeats=1 if quick else 5, include_faithful=not quick,
                                     progress=progress)
    if progress:
        progress('real frames: the pipeline on the water sets at 640x480')
    result['real_frames'] = real_frame_timings(n_frames=6 if quick else 24)
    if graph:
        n = graph_frames or (60 if quick else 300)
        try:
            result['graph'] = graph_benchmark(n_frames=n, progress=progress)
        except (TimeoutError, RuntimeError, OSError) as exc:
            result['graph'] = {'available': False, 'reason': f'{type(exc).__name__}: {exc}'}
    if kill:
        result['kill'] = kill_latency(trials=3 if quick else 20)
    if link:
        _say(progress, 'shore link over the emulated two-host link')
        result['link'] = child_bench('watercraft_control.tools.link_bench', [
            '--minutes', 0, '--kills', 5 if quick else 30, '--cuts', 2 if quick else 5])
    if console:
        _say(progress, 'operator console in a browser over the emulated link')
        result['console'] = child_bench('watercraft_control.tools.console_bench', [
            '--trials', 3 if quick else 20])
    if bags:
        _say(progress, 'bag layer: flush policy and verification')
        result['bags'] = child_bench('watercraft_msgs_py.bag.bench', [
            '--seconds', 2 if quick else 5])
    return result


def _say(progress, text):
    if progress is not None:
        progress(text)


def bench_command(args):
    """Handler of ``watercraft bench``."""
    sizes = []
    for item in args.sizes.split(','):
        try:
            w, h = (int(v) for v in item.lower().split('x'))
        except ValueError:
            raise CommandError(f'bad --sizes entry {item!r} (expected WxH, e.g. 640x480)')
        if w < 64 or h < 48:
            raise CommandError(f'size {item} is too small (at least 64x48)')
        sizes.append((w, h))
    apply_isolated_ros_env()

    def progress(text):
        print(f'bench: {text}', file=sys.stderr, flush=True)

    result = run_bench(quick=args.quick, graph=not args.no_graph, kill=not args.no_kill,
                       sizes=sizes, graph_frames=args.frames, progress=progress,
                       link=not args.no_link, console=not args.no_console,
                       bags=not args.no_bags)
    print(format_table(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
            f.write('\n')
        print(f'wrote {args.json}')
    return 0
