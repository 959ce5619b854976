<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a recorded run beyond this host (bringup and record with
  their network option set it with FASTRTPS_DEFAULT_PROFILES_FILE unless one is
  set already; on one host fastdds_localhost.xml is set instead, without shared
  memory). Only buffer sizes change: the graph behaves as without it, but a recorder that is not scheduled
  for a moment (a loaded machine) finds the messages still waiting.

  * Shared-memory transport: each participant's segment holds the payloads it
    sent until every reader has taken them; the default 512 KiB holds about
    500 messages, half a second of the sim's topics at 1 kHz. 8 MiB hold
    about 8000 (over a second of two legs in real time). The port queue of
    each receiver (default 512 messages) is raised to match.
  * The recorder's readers do not use data sharing (its readers load this
    profile's data_reader QoS, RMW_FASTRTPS_USE_QOS_FROM_XML=1, set by the
    recorder only): with data sharing a reader reads the writer's own memory,
    and a publisher that exits (the sim at the end of a run) takes its last,
    not yet read messages with it. Over the transport they are copies that
    stay until taken.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>hipwalk_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <port_queue_capacity>16384</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>hipwalk_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="hipwalk_recording" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>hipwalk_shm</transport_id>
        <transport_id>hipwalk_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_reader profile_name="hipwalk_recorder_reader" is_default_profile="true">
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
  </data_reader>
</profiles>
