<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for 2 MB point clouds at 10 Hz between processes on one machine: a 32 MB
     shared-memory segment whose messages may be as large (without maxMessageSize a 1.4 MB
     KITTI image never arrives), UDP kept for
     discovery and for peers on other hosts. The launcher sets FASTRTPS_DEFAULT_PROFILES_FILE
     to this file unless the graph YAML or the environment names another. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>latte_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>33554432</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>latte_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="latte_large_clouds" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>latte_shm</transport_id>
        <transport_id>latte_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
