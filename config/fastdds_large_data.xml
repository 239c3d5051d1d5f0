<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for splatblox_ros: LiDAR clouds (0.8-1.5 MB each) over best-effort QoS.

  With Fast DDS's defaults (512 KB shared-memory segments, ~208 KB UDP socket buffers) a best-effort
  subscriber in another process received 2-12 of 81 OS1-32 clouds of the bundled bag; with this
  profile on both sides, 81 of 81 (docs/dds.md). splatblox-launch, splatblox-demo and the tests set
  FASTRTPS_DEFAULT_PROFILES_FILE to this file for their children unless you set it yourself.
  Export it for your LiDAR driver too: the publisher's shared-memory segment must hold the cloud.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>splatblox_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>splatblox_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="splatblox_large_data" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>splatblox_shm</transport_id>
          <transport_id>splatblox_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
