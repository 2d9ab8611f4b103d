"""``watercraft shore``: the shore station over the signed MAVLink 2 link."""
