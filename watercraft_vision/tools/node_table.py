"""The one table of the package's nodes.

It feeds the console scripts (``setup.py`` reads it without importing the package), ``watercraft
run``, the launch file and the benchmarks.  Each entry is ``name: 'module:Class'``; the module
of a node also defines its console-script ``main``.  Kept free of imports so that setup.py
can read it with ``runpy`` before anything is installed.
"""

NODES = {
    'psi_node': 'watercraft_vision.nodes.psi_node:PsiNode',
    'horizon_node': 'watercraft_vision.nodes.horizon_node:HorizonNode',
    'obstacle_node': 'watercraft_vision.nodes.obstacle_node:ObstacleNode',
    'water_node': 'watercraft_vision.nodes.water_node:WaterNode',
    'overlay_node': 'watercraft_vision.nodes.overlay_node:OverlayNode',
    'heading_node': 'watercraft_control.nodes.heading_node:HeadingNode',
    'thrust_node': 'watercraft_control.nodes.thrust_node:ThrustNode',
    'safety_node': 'watercraft_control.nodes.safety_node:SafetyNode',
    'link_node': 'watercraft_control.nodes.link_node:LinkNode',
    'view_stream_node': 'watercraft_control.nodes.view_stream_node:ViewStreamNode',
}

VISION_NODES = ('psi_node', 'horizon_node', 'water_node', 'obstacle_node', 'overlay_node')
CONTROL_NODES = ('heading_node', 'thrust_node', 'safety_node', 'link_node',
                 'view_stream_node')


def node_module(name):
    """Module path of the node ``name`` (``'psi_node'`` -> ``'watercraft_vision.nodes...'``)."""
    try:
        return NODES[name].split(':')[0]
    except KeyError:
        raise ValueError(
            f'unknown node {name!r}; known nodes: {", ".join(sorted(NODES))}') from None


def load_node_class(name):
    """Return the node class registered under ``name`` (e.g. ``'psi_node'``)."""
    import importlib

    module = importlib.import_module(node_module(name))
    return getattr(module, NODES[name].split(':')[1])
