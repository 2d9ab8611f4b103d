"""watercraft bench: runs in a quick mode and reports every field (no timing asserts)."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from watercraft_vision.tools.bench.memory import peak_rss_mb
from watercraft_vision.tools.bench.memory import proc_cpu_s
from watercraft_vision.tools.bench.real_frames import real_frame_timings
from watercraft_vision.tools.bench.report import format_table
from watercraft_vision.tools.bench.stages import stage_timings

STAGES = ('psi', 'horizon', 'horizon_hough', 'water', 'water_faithful', 'obstacles',
          'obstacles_plain_otsu', 'sweep_fast', 'sweep_reference')
RATIOS = {'horizon_vs_hough': ('horizon', 'horizon_hough'),
          'obstacles_vs_plain_otsu': ('obstacles', 'obstacles_plain_otsu'),
          'sweep_fast_vs_reference': ('sweep_fast', 'sweep_reference')}


def test_stage_timings_report_every_stage_and_ratios():
    result = stage_timings(sizes=[(320, 240)], n_scenes=1, repeats=1, include_faithful=False)
    part = result['320x240']
    assert set(part['stages']) == set(STAGES)
    for name in STAGES:
        assert part['stages'][name]['n'] == 1, name
    for label, (ours, base) in RATIOS.items():
        r = part['ratios'][label]
        assert (r['ours'], r['baseline']) == (ours, base)
        assert r['ratio'] == pytest.approx(part['stages'][base]['ms'] /
                                           part['stages'][ours]['ms'])
    # the horizon is judged against the scene's truth beside its time
    assert part['accuracy']['horizon_max_error_px'] >= 0
    assert part['accuracy']['obstacles_found'].endswith('/2')
    table = format_table({'stages': result})
    assert 'stages at 320x240' in table
    for label in RATIOS:
        assert label in table
    assert f'{part["stages"]["psi"]["ms"]:.2f}' in table


def test_real_frame_timings_report_the_whole_vision_step(tmp_path):
    missing = real_frame_timings(data_dir=tmp_path)
    assert missing == {'available': False, 'reason': 'no ../shared/data water sets'}
    assert 'real frames: not run' in format_table({'real_frames': missing})
    folder = tmp_path / 'water' / 'intcatch_lake'
    (folder / 'images').mkdir(parents=True)
    frame = np.zeros((240, 320, 3), np.uint8)
    frame[:100] = (230, 170, 120)
    frame[100:] = (90, 60, 30)
    cv2.imwrite(str(folder / 'images' / 'a.png'), frame)
    (folder / 'labels.jsonl').write_text('{"image": "images/a.png"}\n')
    real = real_frame_timings(n_frames=3, data_dir=tmp_path)
    assert real['available'] and real['frames'] == 1 and real['size'] == '640x480'
    assert {'psi', 'horizon', 'water', 'obstacles'} <= set(real['stages'])
    assert real['total_ms'] >= real['stages']['water'] > 0
    assert 'whole vision step' in format_table({'real_frames': real})


def test_cpu_seconds_and_peak_rss_of_this_process():
    pid = os.getpid()
    assert peak_rss_mb(pid) > 10.0
    assert proc_cpu_s(pid) > 0.0
    assert peak_rss_mb(2 ** 22 + 12345) is None      # no such process


def test_parts_that_could_not_run_are_reported_with_the_reason():
    table = format_table({
        'graph': {'available': False, 'reason': 'TimeoutError: no output of vision/psi'},
        'kill': {'available': False, 'reason': 'kill_bench did not finish in 300.0 s'}})
    assert 'graph over DDS: not run (TimeoutError: no output of vision/psi)' in table
    assert 'kill latency: not run (kill_bench did not finish in 300.0 s)' in table


def test_bad_sizes_are_a_user_error():
    from watercraft_vision.tools.cli import main

    assert main(['bench', '--sizes', '640by480', '--no-graph', '--no-kill']) == 2


@pytest.mark.slow
@pytest.mark.graph
def test_bench_command_quick_prints_and_writes_json(tmp_path):
    out = tmp_path / 'bench.json'
    cmd = [sys.executable, '-m', 'watercraft_vision.tools.cli', 'bench', '--quick', '--sizes',
           '320x240', '--frames', '30', '--json', str(out), '--no-link', '--no-console']
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(out.read_text())
    assert data['quick'] is True
    assert set(STAGES) <= set(data['stages']['320x240']['stages'])
    assert 'stages at 320x240' in proc.stdout
    graph = data['graph']
    assert graph['available'], graph.get('reason')
    assert graph['frames_sent'] == 30
    assert set(graph['topics']) >= {'vision/psi', 'vision/horizon', 'vision/obstacles'}
    assert set(graph['drops']) == {'psi_node', 'horizon_node', 'obstacle_node'}
    for name, node in graph['nodes'].items():
        assert node['peak_rss_mb'] > 10.0, name
        assert node['cpu_percent'] is not None
    assert graph['end_to_end_ms']['median'] is not None
    assert 'end to end (image stamp -> vision/obstacles)' in proc.stdout
    kill = data['kill']
    assert kill['available'], kill.get('reason')
    assert set(kill['kill_latency']) == {'trigger', 'relay', 'heartbeat'}
    assert all(v['trials'] == 3 for v in kill['kill_latency'].values())
    assert 'kill latency' in proc.stdout
    assert 'link' not in data and 'console' not in data       # skipped as asked
    assert data['bags']['available'], data['bags'].get('reason')
    assert any('chunk' in line for line in data['bags']['lines'])
    assert 'bags:' in proc.stdout
