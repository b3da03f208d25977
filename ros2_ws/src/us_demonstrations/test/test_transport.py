"""The recording transport profile: well-formed, shared memory sized for the sim's images, and a
profile the user names already is kept."""
from __future__ import annotations

import xml.etree.ElementTree as ET

from us_demonstrations.transport import FASTDDS_PROFILE, PROFILE_VARIABLES, with_recording_transport

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
FRAME_BYTES = 2 * 256 * 256  # what the sim writes per frame: the image and the ground-truth mask


def _profile() -> ET.Element:
    return ET.parse(FASTDDS_PROFILE).getroot()


def test_the_default_participant_uses_a_large_shared_memory_transport_and_udp() -> None:
    root = _profile()
    participants = root.findall("p:participant", NS)
    assert [p.get("is_default_profile") for p in participants] == ["true"]
    rtps = participants[0].find("p:rtps", NS)
    assert rtps.findtext("p:useBuiltinTransports", namespaces=NS) == "false"
    used = [e.text for e in rtps.findall("p:userTransports/p:transport_id", NS)]
    descriptors = {d.findtext("p:transport_id", namespaces=NS): d
                   for d in root.findall("p:transport_descriptors/p:transport_descriptor", NS)}
    assert sorted(descriptors[t].findtext("p:type", namespaces=NS) for t in used) == ["SHM", "UDPv4"]
    shm = next(descriptors[t] for t in used if descriptors[t].findtext("p:type", namespaces=NS) == "SHM")
    segment = int(shm.findtext("p:segment_size", namespaces=NS))
    assert segment == 16 * 1024 * 1024 and segment // FRAME_BYTES >= 4 * 30  # 4 s of 30 Hz frames
    assert int(shm.findtext("p:port_queue_capacity", namespaces=NS)) == 8192


def test_the_profile_is_set_unless_one_is_named_already() -> None:
    env = {"PATH": "/bin"}
    assert with_recording_transport(env) == {"PATH": "/bin", "FASTRTPS_DEFAULT_PROFILES_FILE": str(FASTDDS_PROFILE)}
    assert env == {"PATH": "/bin"}
    for name in PROFILE_VARIABLES:
        assert with_recording_transport({name: "/mine.xml"}) == {name: "/mine.xml"}
    assert with_recording_transport({PROFILE_VARIABLES[0]: ""})[PROFILE_VARIABLES[0]] == str(FASTDDS_PROFILE)
