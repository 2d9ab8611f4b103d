# Parameters of every watercraft node, with their defaults (ROS 2 params file).
# Use: `watercraft run --params-file config/watercraft.yaml` or
#      `ros2 run watercraft psi_node --ros-args --params-file config/watercraft.yaml`.
# Each node's section is kept by that node's owner; names and units follow interfaces.md
# (SI units, seconds, radians, `_deg` where the name says so).
/**:
  ros__parameters: {}

/**/psi_node:
  ros__parameters: {}

/**/horizon_node:
  ros__parameters: {}

/**/obstacle_node:
  ros__parameters: {}

/**/overlay_node:
  ros__parameters: {}

/**/heading_node:
  ros__parameters: {}

/**/thrust_node:
  ros__parameters: {}

/**/safety_node:
  ros__parameters: {}
