"""The package installs the two usual ways: pip into a fresh venv, and colcon.

Both run offline (the suite may run in a private network namespace): the fresh venv reaches
the project venv's already-installed dependencies through a .pth file, and the package
itself is installed with ``pip install --no-deps --no-build-isolation``.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import sysconfig

import pytest

from watercraft_msgs_py.ros_env import isolated_ros_env
from watercraft_msgs_py.testing import wait_for

ROOT = Path(__file__).resolve().parent.parent
NODES = ('psi_node', 'horizon_node', 'obstacle_node', 'heading_node', 'thrust_node',
         'safety_node')


def _copy_tracked_tree(dest):
    """The repository as git would clone it (tracked and untracked-not-ignored files)."""
    listed = subprocess.run(
        ['git', 'ls-files', '--cached', '--others', '--exclude-standard', '-z'],
        cwd=ROOT, capture_output=True, check=True).stdout.split(b'\0')
    for rel in filter(None, listed):
        src = ROOT / rel.decode()
        if src.is_file():
            target = dest / rel.decode()
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
    return dest


@pytest.fixture(scope='module')
def fresh_venv(tmp_path_factory):
    base = tmp_path_factory.mktemp('fresh')
    source = _copy_tracked_tree(base / 'src')
    venv = base / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    purelib = Path(subprocess.run(
        [str(venv / 'bin' / 'python'), '-c',
         'import sysconfig; print(sysconfig.get_paths()["purelib"])'],
        capture_output=True, text=True, check=True).stdout.strip())
    project_site = sysconfig.get_paths()['purelib']
    # addsitedir also runs the .pth files there (the ROS wheels' bootstrapper among them)
    (purelib / 'project_deps.pth').write_text(f'import site; site.addsitedir({project_site!r})\n')
    env = dict(os.environ, PIP_NO_INDEX='1', PIP_DISABLE_PIP_VERSION_CHECK='1')
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    result = subprocess.run(
        [str(venv / 'bin' / 'python'), '-m', 'pip', 'install', '--no-deps',
         '--no-build-isolation', str(source)], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    return venv


def _env_for(venv):
    # The fresh venv loads the ROS libraries of the project venv (through the .pth file), so
    # the bootstrap flag and LD_LIBRARY_PATH of this process are right for it: keep both
    # (the flag without the library path would load the wrong libraries).
    env = isolated_ros_env()
    env['PATH'] = f'{venv / "bin"}{os.pathsep}{env.get("PATH", "")}'
    env['AMENT_PREFIX_PATH'] = str(venv)
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    return env


def test_pip_install_gives_the_command_and_the_share_files(fresh_venv):
    env = _env_for(fresh_venv)
    result = subprocess.run([str(fresh_venv / 'bin' / 'watercraft'), '--help'],
                            capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage: watercraft' in result.stdout
    share = fresh_venv / 'share' / 'watercraft'
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'watercraft.yaml').is_file()
    assert (share / 'config' / 'fastdds_profile.xml').is_file()
    assert (fresh_venv / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'watercraft').is_file()
    for name in NODES:
        assert (fresh_venv / 'bin' / name).is_file(), name
    # the one helper finds the installed share dir (ament index first), not the source tree
    probe = subprocess.run(
        [str(fresh_venv / 'bin' / 'python'), '-c',
         'from watercraft_msgs_py.paths import find_share_file; '
         'print(find_share_file("config", "watercraft.yaml"))'],
        capture_output=True, text=True, env=env, timeout=60, cwd=fresh_venv)
    assert probe.returncode == 0, probe.stderr
    assert Path(probe.stdout.strip()).is_relative_to(fresh_venv), probe.stdout


def test_an_installed_node_console_script_starts_and_stops_on_sigint(fresh_venv, tmp_path):
    env = _env_for(fresh_venv)
    log = tmp_path / 'safety_node.log'
    with open(log, 'wb') as err:
        proc = subprocess.Popen([str(fresh_venv / 'bin' / 'safety_node')], env=env,
                                stdout=err, stderr=subprocess.STDOUT)
    try:
        import rclpy
        from rclpy.context import Context
        context = Context()
        rclpy.init(context=context)
        try:
            probe = rclpy.create_node('install_probe', context=context)
            wait_for(lambda: proc.poll() is not None or 'safety_node' in
                     probe.get_node_names(), 30, description='safety_node on the graph')
            assert proc.poll() is None, log.read_text()
            assert '/watercraft' in dict(
                (n, ns) for n, ns in probe.get_node_names_and_namespaces()).get(
                    'safety_node', ''), 'default namespace is /watercraft'
            probe.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.terminate()
            code = proc.wait(timeout=15)
    assert code == 0, f'exit {code}:\n{log.read_text()}'


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    colcon = shutil.which('colcon') or str(Path(sys.executable).parent / 'colcon')
    if not Path(colcon).exists():
        pytest.fail('colcon is not installed (requirements-test.txt installs it)')
    workspace = tmp_path_factory.mktemp('colcon') / 'ws'
    _copy_tracked_tree(workspace / 'src' / 'watercraft')
    result = subprocess.run(
        [colcon, 'build', '--event-handlers', 'console_direct-'], cwd=workspace,
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return workspace / 'install' / 'watercraft'


def test_colcon_build_installs_nodes_into_lib_and_share(colcon_install):
    install = colcon_install
    for name in NODES + ('watercraft',):
        assert (install / 'lib' / 'watercraft' / name).is_file(), name
    for rel in ('package.xml', 'config/watercraft.yaml', 'launch/watercraft.launch.py'):
        assert (install / 'share' / 'watercraft' / rel).is_file(), rel
    # the sample bags as bag folders, not only their truth sidecars
    for bag in sorted((ROOT / 'bags').glob('*/metadata.yaml')):
        if bag.parent.name.endswith('_replay'):
            continue
        installed = install / 'share' / 'watercraft' / 'bags' / bag.parent.name
        assert (installed / 'metadata.yaml').is_file(), installed
        assert list(installed.glob('*.mcap')), installed


def test_package_xml_names_only_resolvable_dependencies():
    import xml.etree.ElementTree as ET
    depends = [e.text for e in ET.parse(ROOT / 'package.xml').getroot()
               if e.tag.endswith('depend')]
    # rosdep has no "-pip" keys for these: a rosdep install would fail on them
    assert not [d for d in depends if d.endswith('-pip')], depends
    assert {'launch', 'launch_ros'} <= set(depends), 'the launch file needs them'


def test_shipped_config_gives_the_compass_and_the_steppers_different_ports():
    import yaml
    config = yaml.safe_load((ROOT / 'config' / 'watercraft.yaml').read_text())
    compass = config['/**/heading_node']['ros__parameters']['port']
    steppers = config['/**/thrust_node']['ros__parameters']['port']
    assert compass != steppers


def test_launch_file_runs_the_node_table_with_the_shipped_then_the_extra_params():
    import ast

    from watercraft_vision.tools import node_table

    source = (ROOT / 'launch' / 'watercraft.launch.py').read_text()
    tree = ast.parse(source)
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                and node.module == 'watercraft_vision.tools.node_table'
                for alias in node.names}
    assert {'VISION_NODES', 'CONTROL_NODES'} <= imported
    # the launch file starts every node that has a console script (setup.py's table)
    assert set(node_table.VISION_NODES + node_table.CONTROL_NODES) == set(node_table.NODES)
    declared = [call.args[0].value for call in ast.walk(tree) if isinstance(call, ast.Call)
                and getattr(call.func, 'id', '') == 'DeclareLaunchArgument']
    assert {'params_file', 'extra_params_file', 'namespace'} <= set(declared)
    try:
        from launch import LaunchContext
    except ImportError:
        return  # the launch packages come with a ROS install, not with the PyPI wheels
    import runpy
    module = runpy.run_path(str(ROOT / 'launch' / 'watercraft.launch.py'))
    context = LaunchContext()
    context.launch_configurations.update({'params_file': '/a.yaml',
                                          'extra_params_file': '/b.yaml'})
    nodes = module['node_actions'](context)
    assert [n.node_executable for n in nodes] == list(
        node_table.VISION_NODES + node_table.CONTROL_NODES)


def test_run_sim_from_the_colcon_install_finds_its_bag(colcon_install, tmp_path):
    from exit_probe import ExitProbe

    install = colcon_install
    site = next((install / 'lib').glob('python3*/site-packages'))
    env = {'PYTHONPATH': f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}',
           'AMENT_PREFIX_PATH': f'{install}{os.pathsep}{os.environ.get("AMENT_PREFIX_PATH")}'}
    probe = ExitProbe([install / 'lib' / 'watercraft' / 'watercraft', 'run', '--sim'],
                      cwd=tmp_path, env=env)
    probe.wait_output('the boat starts KILLED')
    probe.stop(signal.SIGINT)
    code, text, _ = probe.finish()
    assert code == 0, text
    bag = install / 'share' / 'watercraft' / 'bags' / 'turn_crossing'
    assert f'camera: {bag} (looped)' in text, text
