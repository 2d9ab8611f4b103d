# Rotary speed switch calibration of the two trolling motors (README, "Propulsion").
# A PLAUSIBLE EXAMPLE ONLY: every boat's switches, couplings and steppers differ, and the two
# switches differ from each other and per approach direction.  Measure yours with
# `watercraft calibrate --port /dev/ttyUSB0` (the wizard writes this file) before trusting it.
# Positions are stepper steps (400 per revolution, cw = increasing), relative to the position
# defined at start-up: both switches at off, where the driver sets the off target with POSN.
# Each detent: [start, end] engaged range (inclusive) approaching clockwise and anticlockwise;
# the stepper aims at the midpoint of their overlap.  -2, -1 astern; 0 off; 1..5 ahead.
steps_per_rev: 400
port:
  axis: 1
  detents:
    -2: {cw: [-90, -78], ccw: [-94, -82]}
    -1: {cw: [-59, -45], ccw: [-63, -49]}
    0: {cw: [-21, -9], ccw: [-25, -13]}
    1: {cw: [11, 22], ccw: [7, 18]}
    2: {cw: [43, 57], ccw: [39, 53]}
    3: {cw: [82, 95], ccw: [78, 91]}
    4: {cw: [112, 124], ccw: [108, 120]}
    5: {cw: [148, 160], ccw: [143, 155]}
starboard:
  axis: 2
  detents:
    -2: {cw: [-83, -72], ccw: [-88, -77]}
    -1: {cw: [-53, -41], ccw: [-58, -46]}
    0: {cw: [-18, -8], ccw: [-23, -13]}
    1: {cw: [15, 27], ccw: [10, 22]}
    2: {cw: [48, 59], ccw: [43, 54]}
    3: {cw: [81, 93], ccw: [76, 88]}
    4: {cw: [115, 125], ccw: [110, 120]}
    5: {cw: [149, 161], ccw: [144, 156]}
# Speed ramp of the stepper controller, set at start: ACCS start Hz, ACCI Hz per step,
# ACCF maximum Hz (<= 40000).  1200 Hz is 3 turns per second at 400 steps per turn.
ramp: {accs: 200, acci: 20, accf: 1200}
