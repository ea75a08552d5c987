<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the finray bring-up (FASTRTPS_DEFAULT_PROFILES_FILE).
  Camera frames (640x480 bgr8 = 921,600 bytes) do not fit Fast DDS's default 512 KiB shared-memory
  segment, so without this they go over UDP loopback in ~15 fragments and, best-effort under load,
  most frames are lost (measured: 12 fps reach the tracker of 60 rendered). A 16 MiB segment keeps
  them on shared memory (measured: ~45 fps with the CPU saturated). UDPv4 stays for discovery and
  for tools in other containers/hosts.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>finray_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>finray_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="finray_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>finray_shm</transport_id>
        <transport_id>finray_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
