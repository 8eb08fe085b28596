<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for the revealnet node and its tests.

  The default shared-memory segment (0.5 MB) is smaller than one 640x480 colour image, so images
  fall back to UDP and frames are lost. This profile gives every participant a 32 MB shared-memory
  segment, plus UDPv4 restricted to the loopback interface for discovery and for anything that
  does not fit, and disables the builtin transports so nothing leaves the machine.
  Use: FASTRTPS_DEFAULT_PROFILES_FILE=<share>/revealnet/config/fastdds_shm.xml
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>revealnet_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
        <maxMessageSize>33554432</maxMessageSize>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>revealnet_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="revealnet_shm_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>revealnet_shm</transport_id>
          <transport_id>revealnet_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>

    <data_writer profile_name="revealnet_default_writer" is_default_profile="true">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="revealnet_default_reader" is_default_profile="true">
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_reader>
  </profiles>
</dds>
