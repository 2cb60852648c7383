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

  Discovery is left at the defaults: a shorter participant lease (2 s, announcements every
  0.25 s) together with 40 initial announcements cost ~10-20 % of the multi-process steps/s in
  interleaved runs (docs/PERFORMANCE.md).
-->
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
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
