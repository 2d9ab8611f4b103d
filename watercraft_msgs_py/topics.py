"""Topic, service and frame names of the watercraft graph.

The one place for names: nodes, tools, tests and bags import them from here.  Names are
relative so the whole graph can be pushed into a namespace; the default namespace is
``DEFAULT_NAMESPACE``.  Only ``DIAGNOSTICS`` is absolute, as ROS convention has it.
"""

DEFAULT_NAMESPACE = '/watercraft'

# Camera (inputs of the vision graph)
CAMERA_IMAGE = 'camera/image_raw'
CAMERA_INFO = 'camera/camera_info'

# Vision
PSI = 'vision/psi'
HORIZON = 'vision/horizon'
OBSTACLE_MASK = 'vision/obstacle_mask'
OBSTACLES = 'vision/obstacles'
OBSTACLE_SCAN = 'vision/obstacle_scan'
OBSTACLES_ENU = 'vision/obstacles_enu'
OVERLAY = 'vision/overlay'
# The free water (water_node): mono8 mask, 255 = water, header of the camera frame; and its
# edge as a PolygonStamped, one image point [column, row] per column step, empty when unknown.
WATER_MASK = 'vision/water_mask'
WATER_EDGE = 'vision/water_edge'

# Compass
HEADING_DEG = 'compass/heading_deg'
COMPASS_IMU = 'compass/imu'

# Propulsion
CMD_VEL = 'cmd_vel'
THRUST_DIFFERENTIAL = 'thrust/differential'
THRUST_DETENTS = 'thrust/detents'
THRUST_JOINT_STATES = 'thrust/joint_states'
THRUST_SWITCHES_AT_OFF = 'thrust/switches_at_off'   # std_srvs/Trigger

# Safety
SAFETY_HEARTBEAT = 'safety/heartbeat'
SAFETY_KILL = 'safety/kill'
# Relay state as sensed by the safety node: true = relay closed (power on the motors and
# the stepper controllers).  Reliable, transient local.  When it goes from false to true
# the stepper controllers have been power-cycled, so their positions must be re-established
# before any motion (thrust_node listens).
SAFETY_RELAY = 'safety/relay'
# The relay line given as a topic by other hardware (std_msgs/Bool, true = closed), used
# when no serial modem-status pin is wired; also what `watercraft sim shore` drives.
SAFETY_RELAY_INPUT = 'safety/relay_input'
SAFETY_TRIGGER_KILL = 'safety/trigger_kill'
SAFETY_REARM = 'safety/rearm'

DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

# Frames (REP 103 / REP 105)
FRAME_CAMERA = 'camera'                    # camera body frame: x forward, y left, z up
FRAME_CAMERA_OPTICAL = 'camera_optical'    # image frame: x right, y down, z forward
FRAME_ENU = 'boat_enu'                     # ENU-aligned frame centred on the boat
FRAME_COMPASS = 'compass'
FRAME_BASE = 'base_link'

# Joint names of the two rotary speed switches
PORT_SWITCH_JOINT = 'port_rotary_switch'
STARBOARD_SWITCH_JOINT = 'starboard_rotary_switch'

# Message types per topic, as rosbags/rosbag2 spell them (for bags and graph checks).
TOPIC_TYPES = {
    CAMERA_IMAGE: 'sensor_msgs/msg/Image',
    CAMERA_INFO: 'sensor_msgs/msg/CameraInfo',
    PSI: 'sensor_msgs/msg/Image',
    HORIZON: 'geometry_msgs/msg/PolygonStamped',
    OBSTACLE_MASK: 'sensor_msgs/msg/Image',
    OBSTACLES: 'geometry_msgs/msg/PoseArray',
    OBSTACLE_SCAN: 'sensor_msgs/msg/LaserScan',
    OBSTACLES_ENU: 'geometry_msgs/msg/PoseArray',
    OVERLAY: 'sensor_msgs/msg/Image',
    WATER_MASK: 'sensor_msgs/msg/Image',
    WATER_EDGE: 'geometry_msgs/msg/PolygonStamped',
    HEADING_DEG: 'std_msgs/msg/Float64',
    COMPASS_IMU: 'sensor_msgs/msg/Imu',
    CMD_VEL: 'geometry_msgs/msg/Twist',
    THRUST_DIFFERENTIAL: 'std_msgs/msg/Float32MultiArray',
    THRUST_DETENTS: 'std_msgs/msg/Int8MultiArray',
    THRUST_JOINT_STATES: 'sensor_msgs/msg/JointState',
    SAFETY_HEARTBEAT: 'std_msgs/msg/Header',
    SAFETY_KILL: 'std_msgs/msg/Bool',
    SAFETY_RELAY: 'std_msgs/msg/Bool',
    SAFETY_RELAY_INPUT: 'std_msgs/msg/Bool',
}
