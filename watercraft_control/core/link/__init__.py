"""The MAVLink 2 shore link, pure: keys, signed framing, the boat's and the shore's protocol.

No rclpy here: the link node (watercraft_control.nodes.link_node) and the shore station
(watercraft_control.shore.station) put these on a UDP socket and on the boat's graph.
"""
