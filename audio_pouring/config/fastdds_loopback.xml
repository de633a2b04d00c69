<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for a graph whose nodes all run on ONE computer: user data over
  UDPv4 on 127.0.0.1 instead of shared memory, and a new participant announced 20
  times in its first 2 s. Every test, the demo and the benchmarks run with it
  (audio_pouring/rosenv.py says what was measured with and without it).
  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=<install>/share/audio_pouring/config/fastdds_loopback.xml
  Across computers, do not: a 127.0.0.1 locator reaches no other host.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="default_participant" is_default_profile="true"><rtps>
    <defaultUnicastLocatorList><locator><udpv4><address>127.0.0.1</address></udpv4></locator>
    </defaultUnicastLocatorList><builtin>
    <discovery_config><initialAnnouncements><count>20</count>
      <period><nanosec>100000000</nanosec></period></initialAnnouncements></discovery_config>
  </builtin></rtps></participant>
</profiles>
