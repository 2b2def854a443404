<?xml version="1.0" encoding="UTF-8" ?>
<!--
  orient_traj's Fast DDS profile: Fast DDS's own transports (shared memory, then UDPv4),
  with the shared-memory ports health-checked in 150 ms instead of 1000 ms.

  A process that sends to another participant's shared-memory port for the first time
  checks that port's listener, and may sleep a third of the port's health-check time
  (333 ms by default) while it holds its participant's send lock: every publisher of that
  process, and its subscribers' acknowledgements, wait with it (eProsima/Fast-DDS#6535).
  The sleep is set by whoever created the port, so each process that uses this profile
  makes such a wait 50 ms (150 ms at most) for everyone who opens its ports.
  orient_traj_node uses it when no Fast DDS profile is given (see README, "The Fast DDS
  profile"); export FASTRTPS_DEFAULT_PROFILES_FILE=<this file> to give it to other
  processes too.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>orient_traj_shm</transport_id>
      <type>SHM</type>
      <healthy_check_timeout_ms>150</healthy_check_timeout_ms>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>orient_traj_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="orient_traj" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>orient_traj_shm</transport_id>
        <transport_id>orient_traj_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
