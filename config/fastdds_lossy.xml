<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of scripts/launch.sh for links that lose packets (launch.sh realtime and link-loss runs):
  the history limit of fastdds_profile.xml (see there), and reliable writers that announce
  what they sent every 10 ms instead of every 3 s.

  A reliable reader delivers a writer's samples in order: one lost datagram holds back every
  later sample of that writer until the writer's next heartbeat lets the reader ask for it
  again. With the default heartbeat period (3 s) a 5 % loss on one host's link stalled its
  topics for seconds. A heartbeat is sent only while a sample is unacknowledged, so the cost is
  small when nothing is lost; the repair takes about one heartbeat period plus the reader's
  response delay (5 ms).
-->
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <!-- Participant discovery: 20 initial announcements 50 ms apart (the default is 5, 100 ms
         apart). 15 processes start over a few seconds on 2 cores; one that comes up after its
         peers' initial burst was found only by its own announcements and the 3 s periodic
         ones, and even the last node created waited 2.0-2.6 s for the start-up barrier. With
         this burst it waited 0.65-0.73 s in 5 of 6 runs (2.59 s in one; 2.36-2.65 s in all
         6 without): six interleaved pairs of seed runs (2026-12-22, quiet machine), start-up
         (launch.sh wall minus mission) 7.0 s against 8.5 s (median pair ratio 0.82), wall 0.89,
         mission time unchanged; seven more pairs timed as whole processes: wall 0.94
         (0.82-1.02), mission steps/s 1.04 (0.94-1.25). The lease and the periodic announcements stay at
         their defaults (shortening those cost steps/s, docs/PERFORMANCE.md). -->
    <participant profile_name="dsn_nav_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="dsn_nav_writer" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>200000</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>200000</max_samples_per_instance>
          <allocated_samples>64</allocated_samples>
        </resourceLimitsQos>
      </topic>
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeatPeriod>
        <nackResponseDelay>
          <sec>0</sec>
          <nanosec>0</nanosec>
        </nackResponseDelay>
      </times>
    </data_writer>
  </profiles>
</dds>
