<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS transports for fpc_ros on one machine (docs/node.md, "Transport").
     Shared memory with 8 MB segments carries whole images between processes (the default 512 kB
     segments cannot, so 0.5-1.4 MB images went over fragmented UDP on loopback and best-effort
     readers lost up to half of them); UDPv4 on 127.0.0.1 only for discovery and as a fallback.
     The launchers (launch_scripts/env.sh, fpc_vo.sh, fpc_vo.launch.py) point
     FASTRTPS_DEFAULT_PROFILES_FILE here only when it is unset: a profile of your own is kept. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>fpc_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>fpc_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="fpc_ros_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>fpc_shm</transport_id>
        <transport_id>fpc_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
