<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for DeepSpatial (SPEC 8): 640x480 RGB-D frames exceed the default 512 KB
     shared-memory segment (p99 235-413 ms and drops). A 16 MB SHM segment plus UDPv4 fixes it. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>deepspatial_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>deepspatial_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="deepspatial_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>deepspatial_shm</transport_id>
        <transport_id>deepspatial_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
