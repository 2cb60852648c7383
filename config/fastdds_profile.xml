<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile used by scripts/launch.sh (FASTRTPS_DEFAULT_PROFILES_FILE: the variable
  Fast DDS 2.14 reads; FASTDDS_DEFAULT_PROFILES_FILE, which launch.sh set until 2026-12-13, is
  ignored by it, so no profile was in effect before).

  Writer history limit. A reliable KEEP_ALL writer keeps every sample for a matched reader
  until that reader acknowledges it. A reader in a killed process never does, and stays
  matched until its participant's lease (20 s by default) runs out; with the default limit of
  5000 samples, publish() then fails ("cannot publish data", measured 8 s after the reader
  was SIGKILLed), which would take a surviving sensor down. 200000 samples is far more than
  any writer of a run can send in 20 s (~1000 messages/s at most); memory grows only while a
  dead reader is still matched (a few MB), and never in a run without faults.

  Discovery: a burst of initial announcements (below). A shorter participant lease (2 s,
  announcements every 0.25 s) together with 40 initial announcements cost ~10-20 % of the
  multi-process steps/s in interleaved runs (docs/PERFORMANCE.md); the lease and the periodic
  announcements stay at the defaults.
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
    </data_writer>
  </profiles>
</dds>
