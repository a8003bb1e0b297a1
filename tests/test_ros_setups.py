"""The ROS set-ups shipped with the package, as `colcon build` installs them: the launch file,
the RViz config, the Foxglove layout, and package.xml's dependencies. ROS launch, RViz and
rosdep are not installable here, so what runs them is not tested: the launch file is compiled
and read, not launched (README)."""

from __future__ import annotations

import ast
import json
import py_compile
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import parse_package
from conftest import REPO

pytestmark = pytest.mark.ros

# Every module particle_sim imports at run time outside the standard library and ROS, and the
# rosdep key that brings it (ros/rosdistro rosdep/python.yaml, or rosdep/particle_sim.yaml).
PYTHON_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba',
               'matplotlib': 'python3-matplotlib', 'yaml': 'python3-yaml', 'tqdm': 'python3-tqdm',
               'mcap': 'python3-mcap-pip', 'mcap_ros2': 'mcap-ros2-support',
               'rerun': 'python3-rerun-sdk-pip', 'distributed': 'python3-distributed-pip',
               'pyarrow': 'python3-pyarrow-pip'}
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'ament_index_python', 'rosidl_runtime_py', 'std_msgs',
               'std_srvs', 'sensor_msgs', 'geometry_msgs', 'visualization_msgs',
               'diagnostic_msgs', 'rosgraph_msgs', 'tf2_msgs'}


@pytest.fixture(scope='module')
def share(colcon_install) -> Path:
    return colcon_install / 'particle_sim' / 'share' / 'particle_sim'


def test_colcon_installs_the_launch_file_rviz_config_and_layout(share):
    for name in ('launch/particle_sim.launch.py', 'rviz/particle_sim.rviz',
                 'foxglove/particle_sim.json', 'rosdep/particle_sim.yaml',
                 'msg_configs/bv_reference.yaml', 'msg_configs/bv_derived_gas.yaml',
                 'msg_configs/bv_thesis.yaml', 'msg_configs/demo_requests/fig5-4_r0.1.yaml'):
        assert (share / name).is_file(), name


def _strings(tree: ast.AST) -> set[str]:
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)}


def test_the_launch_file_compiles_and_names_the_installed_node_and_files(share, colcon_install):
    launch = share / 'launch' / 'particle_sim.launch.py'
    py_compile.compile(str(launch), doraise=True)
    tree = ast.parse(launch.read_text())
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    strings = _strings(tree)
    assert {'particle_sim', 'particle_sim_node', 'params_file', 'rviz', 'rviz2'} <= strings
    exe = colcon_install / 'particle_sim' / 'lib' / 'particle_sim' / 'particle_sim_node'
    assert exe.is_file()  # what launch_ros finds for package particle_sim, particle_sim_node
    # the files it joins onto the package share exist there
    joins = [[a.value for a in n.args if isinstance(a, ast.Constant)]
             for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'attr', '') == 'join']
    assert ['msg_configs', 'bv_reference.yaml'] in joins and ['rviz', 'particle_sim.rviz'] in joins
    for parts in joins:
        assert (share.joinpath(*parts)).is_file(), parts


def test_the_rviz_config_shows_the_node_topics_in_the_chamber_frame(share):
    config = yaml.safe_load((share / 'rviz' / 'particle_sim.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'chamber'
    displays = {d['Name']: d for d in manager['Displays']}
    cloud = [d for d in displays.values() if d['Class'] == 'rviz_default_plugins/PointCloud2']
    assert len(cloud) == 1 and cloud[0]['Topic']['Value'] == '/particle_sim/particles'
    assert cloud[0]['Color Transformer'] == 'Intensity' and cloud[0]['Channel Name'] == 'diameter'
    markers = [d for d in displays.values() if d['Class'] == 'rviz_default_plugins/MarkerArray']
    # the latched outline on its own topic with a transient-local subscription, the live
    # markers volatile: each topic one durability
    assert {(d['Topic']['Value'], d['Topic']['Durability Policy']) for d in markers} == {
        ('/particle_sim/chamber', 'Transient Local'), ('/particle_sim/markers', 'Volatile')}
    tools = {t['Class']: t for t in manager['Tools']}
    assert tools['rviz_default_plugins/PublishPoint']['Topic']['Value'] == '/clicked_point'


def test_the_foxglove_layout_names_the_recorded_topics(share):
    layout = json.loads((share / 'foxglove' / 'particle_sim.json').read_text())
    panels = layout['configById']
    topics = panels['3D!particles']['topics']
    assert topics['/particle_sim/particles']['colorField'] == 'diameter'
    assert {'/particle_sim/markers', '/particle_sim/chamber'} <= set(topics)
    assert panels['RawMessages!events']['topicPath'] == '/particle_sim/events'

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(panels)


def _imported_modules() -> set[str]:
    names = set()
    for path in (REPO / 'particle_sim').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split('.')[0])
    return names


def test_package_xml_declares_every_runtime_dependency_by_its_rosdep_key():
    import sys

    package = parse_package(str(REPO / 'package.xml'))
    declared = {d.name for d in package.exec_depends}
    assert 'python3-scipy' in declared
    third_party = _imported_modules() - set(sys.stdlib_module_names) - {'particle_sim'}
    for module in sorted(third_party):
        key = PYTHON_KEYS.get(module, module if module in ROS_MODULES else None)
        assert key is not None, f'{module}: imported but no rosdep key known for it'
        assert key in declared, f'{module}: package.xml does not declare {key}'
    # the pip keys rosdistro lacks are defined in the shipped rosdep file
    local = yaml.safe_load((REPO / 'rosdep' / 'particle_sim.yaml').read_text())
    assert {'python3-mcap-pip', 'python3-rerun-sdk-pip', 'python3-distributed-pip'} <= set(local)
    for key, rules in local.items():
        assert key in declared and rules['ubuntu']['pip']['packages']
