<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of scripts/launch.sh for links that lose packets (--realtime, --link-loss):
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
