<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the processes `rov-depth sil` and `rov-depth bench` start
  (usable for a graph started by hand: FASTRTPS_DEFAULT_PROFILES_FILE=this file,
  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET; see docs).

  Participants: UDPv4 on 127.0.0.1 only, no shared memory, no multicast;
  discovery by unicast to the local participants' ports. With shared memory, a
  subscriber that joins the domain (ros2 topic echo, a second recorder) makes
  Fast DDS open its shared-memory port from the discovery thread while that
  thread holds the lock of every writer the subscriber matches; the open can
  wait on an interprocess mutex for 0.2-0.35 s, and every publish on those
  writers waits with it. ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST cannot be used
  with this profile: under it rmw_fastrtps adds a shared-memory transport of
  its own. The locators here keep discovery and data on the loopback interface.

  Writers: a 20 ms heartbeat. A reliable message that a busy subscriber's
  transport dropped is resent when the writer's next heartbeat reveals the
  gap: by default after up to 3 s, meanwhile that topic is held back.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>rov_depth_control_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <!-- initial peers: the first 32 participants of the domain on 127.0.0.1 (default 4) -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="rov_depth_control_participant" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports><transport_id>rov_depth_control_loopback_udp</transport_id></userTransports>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="rov_depth_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
