<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile used by scripts/launch.sh (FASTDDS_DEFAULT_PROFILES_FILE).
  Why: 15 processes start on 2 cores; a participant that misses the default 5 initial
  announcements (every 100 ms) of a peer that was still starting is only discovered at the
  next periodic announcement, 3 s later (measured: half the nodes became ready ~3.3 s late).
  Announcing 40 times every 50 ms (2 s) plus every 0.5 s afterwards removes that gap.
-->
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <participant profile_name="dsn_nav_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>40</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
            <leaseDuration><sec>10</sec></leaseDuration>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
