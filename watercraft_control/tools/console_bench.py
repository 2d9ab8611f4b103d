"""The console's kill latency and load: from a KILL press in a real browser to both stepper
switches commanded off on the wire, over an emulated two-host link.

The boat (safety_node, thrust_node, link_node, heading_node and view_stream_node as their own
processes, the sample camera bag played as the picture) runs in one network namespace
(``TwoHostRig``), the shore (``watercraft shore --console``) and headless Chromium in the
other; the link loses 5 % of the datagrams and delays them 50 +- 20 ms each way (tc netem,
or a UDP relay where the kernel has no netem).  Each trial re-arms from the page, drives,
presses KILL and times the press (the page's clock) to the second ``AMOV`` to off on the
wire (the stepper simulator's clock, both CLOCK_REALTIME-aligned here).  While the page
shows the picture at 5 frames/s the shore process's CPU is sampled from /proc.

    python -m watercraft_control.tools.console_bench --trials 20
"""

import argparse
import json
import os
from pathlib import Path
import shutil
import socket
import statistics
import subprocess
import sys
import time

from watercraft_control.tools.link_rig import TwoHostRig
from watercraft_msgs_py.paths import find_share_file

CONSOLE_PORT = 8080
VIEW_PORT = 14560


def _watercraft():
    exe = Path(sys.executable).with_name('watercraft')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'watercraft_vision.tools.cli']


def _cpu_seconds(pid):
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _children(pid):
    try:
        return [int(p) for p in Path(f'/proc/{pid}/task/{pid}/children').read_text().split()]
    except OSError:
        return []


def unavailable_reason():
    from watercraft_msgs_py.netns import netns_unavailable_reason

    why = netns_unavailable_reason()
    if why:
        return why
    if shutil.which('chromium') is None or shutil.which('chromedriver') is None:
        return "no chromium / chromedriver (Debian's chromium and chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return 'no selenium'
    return ''


def headless_chromium():
    """Debian's chromium, headless, driven by selenium (as root: no sandbox; no background
    networking, which this closed network would refuse)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = shutil.which('chromium')
    for arg in ('--headless=new', '--no-sandbox', '--disable-gpu', '--disable-quic',
                '--no-first-run', '--disable-background-networking',
                '--disable-component-update', '--disable-sync', '--window-size=1400,1000',
                '--disable-dev-shm-usage'):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(shutil.which('chromedriver')), options=options)


def is_listening(host, port):
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def _wait(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise TimeoutError(f'{what} not seen within {timeout_s:.0f} s')


def run_bench(trials=20, loss_pct=5.0, delay_ms=50.0, jitter_ms=20.0, cpu_window_s=20.0,
              out=print):
    """Run the bench; returns a dict of figures (latencies in ms, CPU in % of one core)."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    bag = str(find_share_file('bags', 'turn_crossing'))
    rig = TwoHostRig(station=False)
    rig.boat_params['view_stream_node'] = {'port': VIEW_PORT, 'image_topic': 'camera/image_raw',
                                           'key_file': str(rig.key_file)}
    with rig:
        env = dict(rig.env)
        rig.spawn_boat('view_stream_node', [str(Path(sys.executable).with_name(
            'view_stream_node')), '--ros-args', '--params-file', str(rig.params_file)],
            rig.env)
        # only the camera: the sample bag also holds cmd_vel, which must not drive the boat
        rig.spawn_boat('camera', _watercraft() + [
            'bag', 'play', bag, '--loop', '--topics', '/watercraft/camera/image_raw',
            '/watercraft/camera/camera_info'], rig.env)
        impairment = rig.impair(loss_pct, delay_ms, jitter_ms)
        boat = rig.link_target()
        shore_log = open(rig.dir / 'shore.log', 'w')
        shore = rig.pair.popen(rig.pair.shore, _watercraft() + [
            'shore', '--console', '--boat', f'{boat[0]}:{boat[1]}', '--key-file',
            str(rig.key_file), '--view-port', str(VIEW_PORT), '--view-host',
            rig.pair.boat_address, '--relay', 'closed', '--console-port', str(CONSOLE_PORT)],
            env=env, stdout=shore_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        latencies = []
        cpu = None
        try:
            with rig.pair.enter(rig.pair.shore):
                _wait(lambda: is_listening('127.0.0.1', CONSOLE_PORT), 60, 'the console')
                driver = headless_chromium()
                try:
                    driver.get(f'http://127.0.0.1:{CONSOLE_PORT}/')
                    _wait(lambda: driver.execute_script(
                        "return document.getElementById('image').naturalWidth > 0"), 60,
                        'the picture')
                    before = _cpu_seconds(shore.pid)
                    t0 = time.monotonic()
                    frames0 = driver.execute_script('return window.framesShown || 0')
                    time.sleep(cpu_window_s)
                    cpu = 100.0 * (_cpu_seconds(shore.pid) - before) / (time.monotonic() - t0)
                    fps = (driver.execute_script('return window.framesShown || 0') - frames0) \
                        / (time.monotonic() - t0)
                    offset = time.time() - time.monotonic()
                    for trial in range(trials):
                        _wait(lambda: driver.find_element(By.ID, 'rearm').is_enabled(), 30,
                              'RE-ARM enabled')
                        driver.execute_script("neutral(); send({type: 'rearm'});")
                        _wait(lambda: driver.find_element(By.ID, 'state').text == 'ARMED', 15,
                              'ARMED')
                        start = time.monotonic()
                        # as an operator: keys only once the page says they would move it
                        # (both neutral-first rules past)
                        for attempt in range(3):
                            # 'ready', not 'ready (thrust_node not heard)': a thrust_node
                            # diagnostic lost on the impaired link says nothing of its
                            # neutral hold, and keys pressed inside it move nothing
                            driver.execute_script('neutral();')
                            _wait(lambda: driver.find_element(By.ID, 'drive-state').text
                                  == 'ready', 15, 'drive ready')
                            for _ in range(5):          # surge 0.5
                                ActionChains(driver).send_keys(Keys.ARROW_UP).perform()
                            try:
                                rig.wait(lambda: rig.motion_since(start), 5, 'motion')
                                break
                            except TimeoutError:
                                # the boat stopped while the keys were held (a command
                                # timeout on a starved machine): release them, again
                                state = driver.find_element(By.ID, 'drive-state').text
                                if attempt == 2 or not state.startswith('waiting for neutral'):
                                    raise TimeoutError(f'motion not seen within 5 s after '
                                                       f'the keys; the page says {state!r}')
                                out(f'  trial {trial + 1}: {state}; keys again', flush=True)
                        driver.find_element(By.ID, 'kill').click()
                        pressed = driver.execute_script('return window.lastKillAt') / 1000.0
                        pressed_mono = pressed - offset
                        off = rig.wait(lambda: rig.off_since(pressed_mono - 0.001), 5,
                                       'both off')
                        latencies.append(1000.0 * (off - pressed_mono))
                        out(f'  trial {trial + 1}: {latencies[-1]:.1f} ms', flush=True)
                        _wait(lambda: driver.find_element(By.ID, 'state').text == 'KILLED', 5,
                              'KILLED')
                        time.sleep(1.1)      # past the boat's re-arm hold-off
                finally:
                    driver.quit()
        finally:
            if shore.poll() is None:
                shore.send_signal(2)
                shore.wait(15)
            shore_log.close()
    return {
        'link': impairment,
        'trials': len(latencies),
        'kill_press_to_wire_ms': {
            'median': round(statistics.median(latencies), 1) if latencies else None,
            'worst': round(max(latencies), 1) if latencies else None,
            'all': [round(v, 1) for v in latencies]},
        'shore_cpu_percent_of_one_core': None if cpu is None else round(cpu, 1),
        'page_frames_per_s': None if cpu is None else round(fps, 1),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog='python -m watercraft_control.tools.console_bench',
        description='KILL press in a browser to both switches off over an emulated link, '
                    'and the shore process CPU at 5 frames/s.')
    parser.add_argument('--trials', type=int, default=20)
    parser.add_argument('--json', metavar='FILE')
    args = parser.parse_args(argv)
    why = unavailable_reason()
    if why:
        print(f'console bench skipped: {why}')
        return 0
    figures = run_bench(trials=args.trials)
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
