<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS (2.x) transport profile of a recorded graph (us_demonstrations.transport): every
     node's participant gets a shared-memory segment of 16 MiB (Fast DDS default 512 KiB) and a
     port queue of 8192 descriptors (default 512), so a reader that stalls for up to ~4 s loses no
     sample: a full segment makes the writer reuse the oldest buffers still queued for a reader,
     and that reader then drops them, best effort and reliable alike. Otherwise the builtin
     transports (shared memory + UDPv4, default settings). docs/demonstrations.md, "Recording". -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>us_scan_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
      <port_queue_capacity>8192</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>us_scan_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="us_scan_recording" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>us_scan_shm</transport_id>
        <transport_id>us_scan_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
