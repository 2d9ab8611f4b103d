"""The operator console in a real browser, across a two-host link.

The boat (``watercraft run --sim --no-shore``: every node, simulated devices, the sample
camera bag) runs in one network namespace, the shore (``watercraft shore --console``) and
headless Chromium in another, joined by a veth pair of their own.  The page must show the
live picture and heading, KILL must stop both switches, RE-ARM must be refused while a
blocker is set, and closing the page must kill the boat.
"""

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time
import warnings

import pytest
import yaml

from watercraft_control.core.link.keys import write_key_file
from watercraft_control.tools.console_bench import headless_chromium
from watercraft_control.tools.console_bench import is_listening
from watercraft_msgs_py.netns import netns_unavailable_reason
from watercraft_msgs_py.netns import NetnsPair
from watercraft_msgs_py.ros_env import isolated_ros_env

CHROMIUM = shutil.which('chromium') or '/usr/bin/chromium'
CHROMEDRIVER = shutil.which('chromedriver') or '/usr/bin/chromedriver'
LINK_PORT = 14550
VIEW_PORT = 14560
CONSOLE_PORT = 8080


def _skip_reason():
    why = netns_unavailable_reason()
    if why:
        return f'two-host console test: {why}'
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        return "needs Debian's chromium and chromium-driver (./bootstrap test installs them)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return 'needs selenium (requirements-test.txt)'
    return ''


pytestmark = pytest.mark.skipif(bool(_skip_reason()), reason=_skip_reason() or 'ok')


def _watercraft():
    exe = Path(sys.executable).with_name('watercraft')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'watercraft_vision.tools.cli']


def wait_for(predicate, timeout_s, what, describe=None):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        try:
            last = predicate()
        except Exception as exc:  # noqa: BLE001 - the page may be mid-update
            last = exc
        if last and not isinstance(last, Exception):
            return last
        time.sleep(0.1)
    if describe is not None:
        last = describe()
    raise AssertionError(f'timed out after {timeout_s} s waiting for {what} (last: {last!r})')


@pytest.fixture
def boat_and_shore(tmp_path):
    key_file = tmp_path / 'shore_link.key'
    write_key_file(key_file)
    with NetnsPair() as pair:
        params = tmp_path / 'boat_link.yaml'
        params.write_text(yaml.safe_dump({
            '/**/link_node': {'ros__parameters': {
                'key_file': str(key_file), 'bind_address': pair.boat_address,
                'port': LINK_PORT}},
            '/**/view_stream_node': {'ros__parameters': {
                'key_file': str(key_file), 'bind_address': pair.boat_address,
                'port': VIEW_PORT}},
        }))
        env = isolated_ros_env(log_dir=tmp_path / 'roslog')
        env.pop('WATERCRAFT_DDS_LAN', None)
        boat_log = open(tmp_path / 'boat.log', 'w')
        shore_log = open(tmp_path / 'shore.log', 'w')
        boat = pair.popen(pair.boat, _watercraft() + [
            'run', '--sim', '--no-shore', '--ros-args', '--params-file', str(params)],
            env=env, stdout=boat_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        shore = pair.popen(pair.shore, _watercraft() + [
            'shore', '--console', '--boat', f'{pair.boat_address}:{LINK_PORT}',
            '--key-file', str(key_file), '--view-port', str(VIEW_PORT), '--relay', 'closed',
            '--console-port', str(CONSOLE_PORT)],
            env=env, stdout=shore_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
        try:
            yield pair, tmp_path
        finally:
            for proc in (shore, boat):
                if proc.poll() is None:
                    proc.send_signal(2)
            for proc in (shore, boat):
                try:
                    proc.wait(20)
                except subprocess.TimeoutExpired:
                    proc.terminate()
                    proc.wait(10)
            boat_log.close()
            shore_log.close()


def _text(driver, element_id):
    from selenium.webdriver.common.by import By
    return driver.find_element(By.ID, element_id).text


def _rearm(driver, timeout_s=40.0):
    """RE-ARM and confirm, as an operator would, again while the boat refuses (its graph
    may still be starting: 'safety_node not reachable')."""
    from selenium.webdriver.common.by import By

    deadline = time.monotonic() + timeout_s
    while True:
        wait_for(lambda: driver.find_element(By.ID, 'rearm').is_enabled(), 30,
                 'RE-ARM enabled')
        driver.find_element(By.ID, 'rearm').click()
        try:
            wait_for(lambda: driver.find_element(By.ID, 'confirm-yes'), 5, 'the confirmation')
        except AssertionError:
            # the button was disabled again by a state update just before the click (the
            # page ignores a click on a disabled RE-ARM): click again, as an operator would
            if time.monotonic() > deadline:
                raise
            continue
        driver.find_element(By.ID, 'confirm-yes').click()
        answer = wait_for(lambda: _text(driver, 'rearm-result') not in ('', 're-arming…')
                          and _text(driver, 'rearm-result'), 15, 'the answer to RE-ARM')
        if not answer.startswith('refused'):
            break
        if time.monotonic() > deadline:
            raise AssertionError(f'the boat kept refusing the re-arm: {answer}')
        time.sleep(0.5)
    wait_for(lambda: _text(driver, 'state') == 'ARMED', 10, 'ARMED')


def _page_view(driver):
    return {name: _text(driver, name) for name in (
        'state', 'causes', 'drive-state', 'cmd-surge', 'sent-surge', 'detents', 'heartbeat')}


def _drive_ahead(driver, boat_log, attempts=3):
    """Arrow up three times; both switches must come ahead.

    As the page tells an operator: when the boat stopped while the keys were held (a
    command timeout on a starved machine closes thrust_node's neutral-first gate; the page
    then says 'waiting for neutral: release the keys (x)'), release them (x), wait for
    'ready' and press again; when a watchdog killed the boat (nobody pressed KILL), re-arm
    first.  Every attempt's page, and what the boat's thrust and safety
    nodes logged, go into the failure message.
    """
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    seen = []
    for _ in range(attempts):
        for _ in range(3):
            ActionChains(driver).send_keys(Keys.ARROW_UP).perform()
        assert _text(driver, 'cmd-surge') == '0.3'
        try:
            wait_for(lambda: all(int(d) > 0 for d in _text(driver, 'detents').split(' / ')),
                     15, 'both switches ahead')
            return seen
        except AssertionError:
            seen.append(view := _page_view(driver))
            if view['state'] == 'KILLED':
                # nobody pressed KILL: a watchdog did (the page's pings late, so no shore
                # heartbeat; a stalled node; the stepper controller lost)
                warnings.warn(f'the boat was killed while driving: {view}')
                _rearm(driver)
            elif view['drive-state'].startswith('waiting for neutral'):
                warnings.warn(f'the boat stopped while driving: {view}')
            else:
                break
        ActionChains(driver).send_keys('x').perform()
        wait_for(lambda: _text(driver, 'drive-state') == 'ready', 30, 'ready after neutral')
    said = ''.join(line for line in boat_log.read_text().splitlines(keepends=True)
                   if 'thrust_node]' in line or 'safety_node]' in line)
    raise AssertionError(f'both switches never came ahead; the page each time: {seen}; '
                         f'the boat said:\n{said}')


def test_console_shows_the_boat_and_kills_it(boat_and_shore):
    from selenium.webdriver.common.by import By

    pair, tmp_path = boat_and_shore
    with pair.enter(pair.shore):
        # the shore process imports, then serves: a page asked for earlier is refused
        wait_for(lambda: is_listening('127.0.0.1', CONSOLE_PORT), 60, 'the console server')
        driver = headless_chromium()
        try:
            driver.get(f'http://127.0.0.1:{CONSOLE_PORT}/')
            # the live picture and heading from the boat
            wait_for(lambda: driver.execute_script(
                "const i = document.getElementById('image'); return i.complete && "
                "i.naturalWidth > 0 && !document.querySelector('.frame').classList"
                ".contains('stale');"), 60, 'a live picture')
            heading = wait_for(lambda: re.fullmatch(r'\d+(\.\d)? °', _text(driver, 'heading')),
                               20, 'a heading')
            assert 0.0 <= float(heading.group(0).split()[0]) < 360.0
            assert 'stale' not in driver.find_element(By.ID, 'heading').get_attribute('class')
            # the boat starts killed; RE-ARM, then drive by keyboard
            wait_for(lambda: _text(driver, 'state') == 'KILLED', 20, 'KILLED at start')
            _rearm(driver)
            # as an operator reads it: keys held before the boat takes neutral move nothing
            wait_for(lambda: _text(driver, 'drive-state') == 'ready', 30, 'drive ready',
                     describe=lambda: (_text(driver, 'state'), _text(driver, 'drive-state'),
                                       _text(driver, 'causes')))
            _drive_ahead(driver, tmp_path / 'boat.log')
            # KILL: both switches off
            driver.find_element(By.ID, 'kill').click()
            wait_for(lambda: _text(driver, 'state') == 'KILLED', 3, 'KILLED after KILL')
            wait_for(lambda: _text(driver, 'detents') == '0 / 0', 5, 'both switches off')
            assert _text(driver, 'cmd-surge') == '0.0'
            # a blocker set: RE-ARM disabled, and refused by the boat when forced
            driver.find_element(By.ID, 'relay').click()
            wait_for(lambda: 'relay' in _text(driver, 'blockers'), 10, 'the relay blocker')
            assert not driver.find_element(By.ID, 'rearm').is_enabled()
            driver.execute_script("send({type: 'rearm'});")
            result = wait_for(lambda: _text(driver, 'rearm-result').startswith('refused')
                              and _text(driver, 'rearm-result'), 10, 'a refused re-arm')
            assert 'relay' in result
            assert _text(driver, 'state') == 'KILLED'
            driver.find_element(By.ID, 'relay').click()          # close it again
            wait_for(lambda: _text(driver, 'blockers') == '', 10, 'no blocker')
            _rearm(driver)
            # closing the page kills the boat, which stays killed when a page returns
            driver.execute_script('window.open("about:blank", "_blank");')
            console, blank = driver.window_handles[0], driver.window_handles[1]
            driver.switch_to.window(console)
            driver.close()
            driver.switch_to.window(blank)
            time.sleep(2.0)      # longer than the boat's heartbeat timeout: it is killed
            driver.get(f'http://127.0.0.1:{CONSOLE_PORT}/')
            wait_for(lambda: _text(driver, 'state') == 'KILLED', 20, 'KILLED after closing')
            causes = _text(driver, 'causes')
            assert 'heartbeat' in causes, causes
        finally:
            driver.quit()
    shore_log = (tmp_path / 'shore.log').read_text()
    assert 'heartbeat OFF: no console page open' in shore_log
