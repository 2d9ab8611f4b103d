<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for the watercraft graph (platform.md, "Large images").
  A 640x480 rgb8 frame (921,600 B) does not fit Fast DDS's default 512 KB shared-memory
  segment: best-effort subscribers then lose about half the frames.  This profile gives
  each participant a 16 MB shared-memory segment and a UDP transport bound to 127.0.0.1
  (discovery and any fallback stay on this machine).  For a boat talking to a shore laptop
  over the LAN, remove the interface whitelist (see README, "Running on the boat").
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>watercraft_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>watercraft_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="watercraft_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>watercraft_shm</transport_id>
          <transport_id>watercraft_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
