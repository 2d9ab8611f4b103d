"""``watercraft bench``: every part in one run, one JSON document and the tables.

Four parts: the stages on one core (``stages``), the whole vision step on real water-set
frames (``real_frames``), the vision graph over DDS (``graph``) and the kill latency of
``watercraft_control.tools.kill_bench`` (few trials with ``--quick``).
Timings are printed, never asserted; the targets are 30 Hz at 640x480 with no frame
dropped and a median end-to-end latency of at most 50 ms.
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


def kill_latency(trials=3, timeout_s=300.0):
    """``watercraft_control.tools.kill_bench`` in a child process; its JSON, or why not."""
    with tempfile.TemporaryDirectory(prefix='watercraft_kill_') as tmp:
        path = Path(tmp) / 'kill.json'
        cmd = [sys.executable, '-m', 'watercraft_control.tools.kill_bench', '--trials',
               str(int(trials)), '--json', str(path)]
        try:
            proc = subprocess.run(cmd, env=isolated_ros_env(), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {'available': False, 'reason': f'kill_bench did not finish in {timeout_s} s'}
        if not path.exists():
            tail = '\n'.join((proc.stderr or '').splitlines()[-5:])
            return {'available': False, 'reason': f'kill_bench exited {proc.returncode}: {tail}'}
        data = json.loads(path.read_text())
        data['available'] = True
        data['exit_status'] = proc.returncode
        return data


def run_bench(quick=False, graph=True, kill=True, sizes=SIZES, graph_frames=None,
              progress=None):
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
    return result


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
                       sizes=sizes, graph_frames=args.frames, progress=progress)
    print(format_table(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
            f.write('\n')
        print(f'wrote {args.json}')
    return 0
