<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS 2.14 (rmw_fastrtps_cpp) confined to this host's loopback: the only transport is
  UDPv4 on 127.0.0.1 (the built-in UDP and shared-memory transports are off), there is no
  multicast locator, and participants find each other by unicast SPDP to the well-known ports
  of participant ids 0..maxInitialPeersRange-1 on 127.0.0.1.

  The `fleet` commands select this file (FASTRTPS_DEFAULT_PROFILES_FILE) together with
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST when none of FASTRTPS_DEFAULT_PROFILES_FILE,
  ROS_DISCOVERY_SERVER or ROS_AUTOMATIC_DISCOVERY_RANGE is set (cnmpc_fleet/ros/dds_env.py).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>fleet_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- Ping the ports of this many participant ids per host (Fast DDS default: 4). A
             process past that number would otherwise not discover the ones it does not ping. -->
        <maxInitialPeersRange>64</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="fleet_loopback" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>fleet_loopback_udp</transport_id>
        </userTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
