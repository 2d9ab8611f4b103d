# Parameters of every watercraft node, with their defaults (ROS 2 params file).
# Use: `watercraft run --params-file config/watercraft.yaml` or
#      `ros2 run watercraft psi_node --ros-args --params-file config/watercraft.yaml`.
# One section per node; units are SI (seconds, radians; `_deg` where the name says so).  A
# wrong type or a value out of range stops the node at start-up with one line; what the boat
# sees or does is read only while running unless the node's allow_runtime_changes is true
# (README, "Parameters").
/**:
  ros__parameters: {}

/**/psi_node:
  ros__parameters:
    wavelength_nm: 415.0        # nm, PSI wavelength (400..695 in 5 nm steps); 0 = automatic
    auto_interval_s: 10.0       # s, automatic wavelength chosen again after this long
    stale_after_s: 2.0          # s without a camera frame: WARN in diagnostics
    allow_runtime_changes: false  # true: the wavelength may change while running

/**/horizon_node:
  ros__parameters:
    blur_sigma: 1.0             # px, Gaussian standard deviation before the gradient
    candidates: 10              # candidates scored per frame
    variant: improved           # improved | faithful (Algorithm 2 as written)
    temporal: true              # previous horizon as a prior (improved variant)
    stale_after_s: 2.0          # s without a PSI frame: WARN in diagnostics
    allow_runtime_changes: false  # true: the detector settings may change while running

/**/obstacle_node:
  ros__parameters:
    camera_height_m: 1.5        # m above the water, for ranges on a flat sea
    horizontal_fov_deg: 60.0    # deg, used until a CameraInfo of the image's size arrives
    variant: improved           # improved | faithful (Algorithm 3 as written)
    scale_min: 0.0              # px^2, smallest scale (variance t); 0 = the variant's
    scale_max: 0.0              # px^2, largest scale; 0 = the variant's (improved 1..8,
    scale_step: 0.0             #   faithful 0.1..12 step 0.1)
    bins: 0                     # histogram bins; 0 = the variant's (improved 128, faithful 255)
    persistence_k: 2            # an obstacle is published when seen in k ...
    persistence_n: 3            # ... of the last n frames (rejects wave glints)
    scan_beams: 181             # beams of vision/obstacle_scan across the field of view
    frame_buffer: 5             # PSI frames waiting for their horizon (matched by stamp)
    use_water_mask: false       # true: search water_node's vision/water_mask, not all below
                                #   the horizon (frames then wait for their mask)
    heading_timeout_s: 2.0      # s; an older compass heading gives no vision/obstacles_enu
    allow_runtime_changes: false  # true: all but frame_buffer may change while running

/**/water_node:
  ros__parameters:
    variant: improved           # improved | faithful (the sky/shore/water model as restated)
    grid_cols: 0                # cells of the model's grid; 0 = the preset's (64 x 48)
    grid_rows: 0
    edge_step_px: 8             # column step of vision/water_edge
    use_horizon: true           # the frame's horizon as a prior (matched by stamp)
    frame_buffer: 3             # camera frames waiting for their horizon
    stale_after_s: 2.0          # s without a camera frame: WARN in diagnostics
    allow_runtime_changes: false  # true: the model settings may change while running

/**/overlay_node:
  ros__parameters:
    camera_height_m: 1.5        # m above the water: an obstacle's foot row from its range
    horizontal_fov_deg: 60.0    # deg, used until a CameraInfo of the image's size arrives
    max_wait_s: 0.3             # s an image waits for its obstacles before it is drawn without
    heading_timeout_s: 2.0      # s; an older compass heading is not drawn
    buffer_size: 8              # images held at most while waiting (read only)
    max_rate_hz: 10.0           # most overlays per second of image time (0 = every image)

/**/heading_node:
  ros__parameters:
    # Fluxgate compass, NMEA 0183 HDG/HDM/HDT (README, "Compass").
    # A placeholder: set the compass adapter's stable name (ls -l /dev/serial/by-id/) in
    # your own params file; the compass and the stepper controller are two devices.
    port: /dev/serial/by-id/SET-ME-compass-adapter  # or a pty link (`watercraft sim
                                  # compass`: /tmp/watercraft/compass); absent at start is fine
    baud: 4800                    # 8N1; KVH 4800, Honeywell HMR3000 19200
    timeout_s: 1.5                # s: no heading older than this is published; ERROR after
    heading_reference: magnetic   # magnetic | true
    magnetic_variation_deg: 0.0   # deg, east positive; used when the sentence has none
    heading_stddev_deg: 1.0       # deg, yaw variance of compass/imu
    frame_id: compass
    sentences: HDG,HDM,HDT        # types to publish; pick one if the device sends several
    read_timeout_s: 0.1           # s, one serial read (bounds shutdown latency)
    reconnect_max_s: 1.0          # s, longest wait between attempts to reopen the port
    allow_runtime_changes: false  # true: all but port, baud and the serial timing may change

/**/thrust_node:
  ros__parameters:
    # Two rotary speed switches turned by a KTA-290 style stepper controller
    # (README, "Propulsion"; port axis 1, starboard axis 2).
    # A placeholder, like the compass's: the stepper controller's stable name.
    port: /dev/serial/by-id/SET-ME-stepper-controller  # or a pty link (`watercraft sim
                                  # steppers`: /tmp/watercraft_steppers); absent at start is fine
    baud: 57600                   # 8N1
    calibration_file: ''          # '' = the installed config/rotary_switches.yaml
    max_surge_speed: 1.5          # m/s of cmd_vel linear.x that means full throttle
    max_yaw_rate: 0.6             # rad/s of cmd_vel angular.z (left +) for full steering
    steering_throttle_mix: 0.5    # 0..1 priority on saturation (ArduPilot MOT_STR_THR_MIX)
    thrust_asymmetry: 2.5         # ahead / astern thrust (MOT_THST_ASYM): 5 ahead, 2 astern
    cmd_timeout_s: 0.5            # s: older commands stop both switches
    kill_timeout_s: 0.5           # s: a kill state unheard this long stops both (the safety
                                  # node republishes every 0.1 s)
    detent_interval_s: 0.25       # s: at most one detent step per switch per interval
    reverse_delay_s: 1.0          # s at off before reversing (ArduPilot MOT_REV_DELAY)
    hysteresis: 0.2               # detents: extra band before leaving a detent (0..0.5)
    neutral_hold_s: 0.2           # s of neutral command needed after a kill, re-arm,
                                  # timeout or refusal before motion (< cmd_timeout_s)
    command_refuse_ratio: 1.5     # cmd_vel beyond 1.5 x the maxima is refused, not clipped
    command_min_interval_s: 0.01  # s; faster commands are coalesced (the newest wins)
    update_period_s: 0.05         # s, control update (slew, timeouts), steady clock
    poll_period_s: 0.2            # s, PSTT position poll; also the liveness check
    count_offset_steps: 10000     # steps added on the wire: a reset controller's count 0
                                  # then lies far from every switch position (README)
    reply_timeout_s: 0.1          # s to wait for one reply line
    retries: 2                    # retries before the controller counts as lost
    diagnostics_period_s: 1.0     # s
    allow_runtime_changes: false  # true: the cmd_vel scaling and mixing may change running

/**/safety_node:
  ros__parameters:
    # The shore kill switch (thesis appendix A): the relay in both power circuits, the
    # shore heartbeat, software triggers.  Starts killed; `safety/rearm` clears the kill only
    # when every source is clear.
    heartbeat_timeout_s: 0.5      # s without safety/heartbeat -> kill (10 Hz shore
                                  # heartbeat; a 1 Hz ground station such as MAVProxy
                                  # needs 3.0, or `set heartbeat 10` there)
    heartbeat_qos_deadline: false # true: also request a DDS deadline of heartbeat_timeout_s
                                  # (the publisher must offer <= it); false accepts any
                                  # reliable publisher (the watchdog times it either way)
    relay_port: ''                # serial port sensing the relay on a modem-status pin;
                                  # '' = relay state from safety/relay_input
    relay_pin: cts                # cts | dsr | cd: asserted = relay closed (loop from DTR/RTS)
    relay_invert: false           # true if the sense pin is asserted while the relay is open
    relay_poll_period_s: 0.01     # s, relay pin polling (own thread)
    relay_reopen_period_s: 1.0    # s between attempts to reopen a lost relay port
    relay_input_timeout_s: 0.0    # s; a safety/relay_input reading older counts as open
                                  # (0 = last reading holds)
    relay_required: true          # re-arm needs the relay known closed
    kill_on_thrust_failure: false # kill when thrust_node reports ERROR on /diagnostics
    thrust_diagnostic_name: thrust_node   # substring of its status name
    thrust_diagnostic_timeout_s: 3.0      # s; silent thrust diagnostics count as a failure
    watchdog_period_s: 0.02       # s, heartbeat watchdog (steady clock)
    stall_kill_s: 0.5             # s; a stall of this node itself longer than this kills
                                  # (keep <= thrust_node kill_timeout_s)
    rearm_holdoff_s: 0.3          # s; no re-arm until the kill is this old (every node has
                                  # heard it)
    kill_publish_period_s: 0.1    # s, kill state republished (thrust_node kill_timeout_s)
    diagnostics_period_s: 1.0     # s

/**/link_node:
  ros__parameters:
    # The boat's end of the shore link: signed MAVLink 2 over UDP, the only thing on the LAN.
    # Unsigned, wrongly signed, replayed and stale frames are dropped and counted.
    port: 14550                   # UDP port the boat listens on
    bind_address: 0.0.0.0         # every interface of the boat
    peers: ''                     # host:port,... that always get telemetry (senders of
                                  # signed frames get it anyway)
    key_file: ~/.config/watercraft/shore_link.key   # 0600; `watercraft shore keygen`
    timestamp_file: ''            # '' = key_file + .timestamps (replay protection)
    system_id: 1                  # the boat's MAVLink system id
    link_id: 0                    # its signing link id
    max_delay_s: 1.0              # s a frame may be held back beyond its best transit time
    peer_timeout_s: 5.0           # s; a silent sender gets no more telemetry
    telemetry_period_s: 0.2       # s, HEARTBEAT, SYS_STATUS, ATTITUDE, VFR_HUD, detents, ...
    heartbeat_deadline_s: 0.5     # s, deadline offered on safety/heartbeat (<= safety_node's
                                  # heartbeat_timeout_s)
    max_surge_speed: 1.5          # m/s of a full MANUAL_CONTROL x (as thrust_node)
    max_yaw_rate: 0.6             # rad/s of a full MANUAL_CONTROL r (as thrust_node)
    neutral_band: 0.05            # MANUAL_CONTROL within this fraction of full scale = neutral
    safety_diagnostic_name: safety_node   # its status on /diagnostics (kill causes)
    diagnostics_period_s: 1.0     # s

/**/view_stream_node:
  ros__parameters:
    # The boat's picture and diagnostics for the shore console: a read-only TCP stream,
    # newest frame only, to clients that prove the shore link's key.
    port: 14560                   # TCP port of the view stream
    bind_address: 0.0.0.0         # every interface of the boat
    key_file: ~/.config/watercraft/shore_link.key   # the same file as link_node's
    image_topic: vision/overlay   # the picture to send
    rate_hz: 5.0                  # pictures per second at most
    jpeg_quality: 70              # 1..100
    max_width: 640                # px; wider pictures are scaled down
    diagnostics_period_s: 1.0     # s, the diagnostics summary to the shore
