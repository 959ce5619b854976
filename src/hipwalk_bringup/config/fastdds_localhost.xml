<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a hipwalk graph on one host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
  bringup's default): every hipwalk process loads it, unless a Fast DDS profile is set
  already (hipwalk_control.ros.dds.choose_dds_transport, which says why).

  * One transport, UDP bound to 127.0.0.1: nothing leaves this host, and no shared
    memory. (rmw_fastrtps's own LOCALHOST setup adds a shared-memory transport, which
    a process killed with SIGKILL leaves behind in a state Fast DDS 2.14 does not
    recover from for the writers that talk to its successor.)
  * Discovery as LOCALHOST does it: unicast announcements to the first 32 participants
    of the domain on 127.0.0.1, so any node on this host (a `ros2` command, a probe
    with the middleware's defaults) finds the graph and is found.
  * Socket buffers of 4 MiB (the kernel caps them at net.core.rmem_max and wmem_max):
    the default 208 KiB hold a few hundred datagrams, a fraction of a second of a graph
    at 1 kHz. A reader whose socket is full loses what comes next; a reliable writer
    sends it again from its history.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>hipwalk_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="hipwalk_localhost" is_default_profile="true">
    <rtps>
      <builtin>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>hipwalk_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
