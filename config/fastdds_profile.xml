<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile used by scripts/launch.sh (FASTRTPS_DEFAULT_PROFILES_FILE: the
  variable Fast DDS 2.14 reads; FASTDDS_DEFAULT_PROFILES_FILE, used until 2026-12-13, is
  ignored by it, so this file was not in effect before).
  Why: 15 processes start on 2 cores; a participant that misses the default 5 initial
  announcements (every 100 ms) of a peer that was still starting is only discovered at the
  next periodic announcement, 3 s later. Announcing 40 times every 50 ms (2 s) plus every
  0.25 s afterwards removes that gap.
  Lease 2 s: a killed process's participant (and so its readers) is removed within 2 s.
  Until then a reliable KEEP_ALL writer keeps every sample for the dead reader, and after
  ~5000 of them publish() fails (measured: "cannot publish data" ~8 s after the reader was
  SIGKILLed under the default 20 s lease), which would take a surviving sensor down.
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
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
            <leaseDuration><sec>2</sec></leaseDuration>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
