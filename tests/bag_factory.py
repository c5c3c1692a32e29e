"""ROS bags written with rosbags' own writers from the repository's real files.

``real_session()`` gathers them once: the two-person face clip's 56 frames, the faces
the project's detector finds in them (the ROS4HRI boxes), five seconds of the pyannote
sample's speech (6.0 s to 11.0 s of it, the clip's length) and the STM utterances inside
them (two voices). ``write_bag`` writes that session in one of three forms: ROS 2 MCAP,
ROS 2 SQLite3 or ROS 1, with the ROS4HRI definitions of tests/data/real/ros4hri/msg.
"""

from __future__ import annotations

import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REAL = Path(__file__).resolve().parent / "data" / "real"
GIF = REAL / "faces" / "two_people_head_pose.gif"
WAV = REAL / "pyannote_sample.wav"
STM = REAL / "pyannote_sample.stm"
HRI_MSGS = REAL / "ros4hri" / "msg"
NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # the bag's first message
AUDIO_FROM_S, AUDIO_TO_S = 6.0, 11.0  # of the pyannote sample
FPS = 12.5
BLOCK = 1600  # samples: 0.1 s at 16 kHz
# ROS4HRI ids: voices and faces are random ids of a few letters; people.csv maps them.
VOICES = {"Diane": "v7kd2", "Sheila": "vq3b8"}
FACE_IDS = ("f4h2a", "fz9c1")  # the left face (Diane), the right (Sheila)
SCENE = "/scene_camera/image/compressed"
EYE = "/head_front_camera/rgb/image_raw"
EYE_FRAME = "head_front_camera_rgb_optical_frame"
PEOPLE = (
    "id,role,name,aliases\nA,human,Diane,v7kd2;f4h2a\nB,human,Sheila,vq3b8;fz9c1\n"
    "robot,robot,ARI,\n"
)


@dataclass
class RealSession:
    frames: list[np.ndarray]  # (H, W, 3) BGR
    jpegs: list[bytes]  # the frames as JPEG (the scene camera's messages)
    times: list[int]  # ns
    boxes: list[list[tuple[float, float, float, float, float]]]  # per frame: x, y, w, h, score
    pcm: np.ndarray  # int16 mono at 16 kHz, from T0
    utterances: list[tuple[str, float, float, str]]  # speaker, start, end (s from T0), text


_SESSION: RealSession | None = None


def real_session() -> RealSession:
    global _SESSION
    if _SESSION is not None:
        return _SESSION
    import cv2
    from PIL import Image

    from mhri_replay.recorders.face_detector import FaceDetector

    detector = FaceDetector()
    frames, jpegs, boxes = [], [], []
    with Image.open(GIF) as im:
        for k in range(im.n_frames):
            im.seek(k)
            bgr = np.ascontiguousarray(np.asarray(im.convert("RGB"))[:, :, ::-1])
            frames.append(bgr)
            jpegs.append(cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
            b, s, _ = detector.detect(bgr)
            boxes.append(
                sorted(
                    (tuple(map(float, (*bb, sc))) for bb, sc in zip(b, s, strict=True)),
                    key=lambda x: x[0],
                )
            )
    times = [T0 + round(k * NS / FPS) for k in range(len(frames))]
    with wave.open(str(WAV), "rb") as w:
        rate = w.getframerate()
        pcm = np.frombuffer(w.readframes(w.getnframes()), "<i2")
    pcm = pcm[round(AUDIO_FROM_S * rate) : round(AUDIO_TO_S * rate)].copy()
    utts = []
    for line in STM.read_text().splitlines():
        _, _, who, a, b, text = line.split(" ", 5)
        if float(a) >= AUDIO_FROM_S and float(b) <= AUDIO_TO_S:
            utts.append((who, float(a) - AUDIO_FROM_S, float(b) - AUDIO_FROM_S, text))
    _SESSION = RealSession(frames, jpegs, times, boxes, pcm, utts)
    return _SESSION


# audio_common's ROS 2 rewrite (mgonzs13/audio_common): AudioStamped, the format inside
AUDIO_V2 = {
    "audio_common_msgs/msg/AudioInfo": "int8 format\nint32 channels\nint32 rate\nint32 chunk\n",
    "audio_common_msgs/msg/AudioData": "float32[] float32_data\nint32[] int32_data\n"
    "int16[] int16_data\nint8[] int8_data\n"
    "uint8[] uint8_data\n",
    "audio_common_msgs/msg/Audio": "audio_common_msgs/AudioInfo info\n"
    "audio_common_msgs/AudioData audio_data\n",
    "audio_common_msgs/msg/AudioStamped": "std_msgs/Header header\naudio_common_msgs/Audio audio\n",
}


def typestore(ros1: bool, audio_v2: bool = False):
    """The distribution's types with ROS4HRI's (from the real .msg files) and
    audio_common's (ros-drivers', or with ``audio_v2`` the ROS 2 rewrite's)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from mhri_replay.recorders.formats.bag_files import EXTRA_MSGS

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
    types: dict = {}
    for name in ("LiveSpeech", "NormalizedRegionOfInterest2D"):
        types.update(
            get_types_from_msg((HRI_MSGS / f"{name}.msg").read_text(), f"hri_msgs/msg/{name}")
        )
    audio = (
        AUDIO_V2
        if audio_v2
        else {k: v for k, v in EXTRA_MSGS.items() if k.startswith("audio_common_msgs")}
    )
    for name, text in audio.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class BagWriter:
    """One writer over rosbags' ROS 1 and ROS 2 writers: connections by topic."""

    def __init__(self, path: Path, form: str, audio_v2: bool = False):
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        self.ros1 = form == "ros1"
        self.store = typestore(self.ros1, audio_v2)
        if self.ros1:
            self.w = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if form == "mcap" else StoragePlugin.SQLITE3
            self.w = Writer2(path, version=9, storage_plugin=plugin)
        self.w.open()
        self.conns: dict[str, object] = {}
        self.seq = 0

    def header(self, t_ns: int, frame_id: str = ""):
        T = self.store.types
        stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // NS, nanosec=t_ns % NS)
        if self.ros1:
            self.seq += 1
            return T["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def msg(self, msgtype: str, **fields):
        return self.store.types[msgtype](**fields)

    def write(self, topic: str, msgtype: str, t_ns: int, msg, msgdef: str | None = None) -> None:
        if topic not in self.conns:
            kw = (
                {"msgdef": msgdef, "rihs01" if not self.ros1 else "md5sum": "0" * 32}
                if msgdef
                else {"typestore": self.store}
            )
            self.conns[topic] = self.w.add_connection(topic, msgtype, **kw)
        data = (
            self.store.serialize_ros1(msg, msgtype)
            if self.ros1
            else self.store.serialize_cdr(msg, msgtype)
        )
        self.w.write(self.conns[topic], t_ns, data)

    def close(self) -> None:
        self.w.close()


def write_bag(path: Path, form: str, raw_eye: bool = True, stamped_audio: bool = True) -> Path:
    """The real session as a bag: the clip on both cameras (scene as CompressedImage JPEG,
    eye as raw bgr8 Image or JPEG), the speech as audio blocks (AudioDataStamped, or
    AudioData with its AudioInfo, received when the block's last sample is in), the STM
    as LiveSpeech of two voices (an incremental at the start, the final at the end), and
    the detector's boxes as ROS4HRI ROIs on the eye camera."""
    s = real_session()
    h, w = s.frames[0].shape[:2]
    bag = BagWriter(path, form)
    events: list[tuple[int, int, str, str, object]] = []  # (receive, order, topic, type, msg)
    for k, (t, frame, jpeg) in enumerate(zip(s.times, s.frames, s.jpegs, strict=True)):
        events.append(
            (
                t + 1000,
                0,
                SCENE,
                "sensor_msgs/msg/CompressedImage",
                bag.msg(
                    "sensor_msgs/msg/CompressedImage",
                    header=bag.header(t, "scene"),
                    format="jpeg",
                    data=np.frombuffer(jpeg, np.uint8),
                ),
            )
        )
        if raw_eye:
            eye = bag.msg(
                "sensor_msgs/msg/Image",
                header=bag.header(t, EYE_FRAME),
                height=h,
                width=w,
                encoding="bgr8",
                is_bigendian=0,
                step=w * 3,
                data=frame.reshape(-1),
            )
            events.append((t + 2000, 1, EYE, "sensor_msgs/msg/Image", eye))
        else:
            events.append(
                (
                    t + 2000,
                    1,
                    EYE + "/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    bag.msg(
                        "sensor_msgs/msg/CompressedImage",
                        header=bag.header(t, EYE_FRAME),
                        format="jpeg",
                        data=np.frombuffer(jpeg, np.uint8),
                    ),
                )
            )
        for face_id, (x, y, bw, bh, c) in zip(FACE_IDS, s.boxes[k], strict=False):
            roi = bag.msg(
                "hri_msgs/msg/NormalizedRegionOfInterest2D",
                header=bag.header(t, EYE_FRAME),
                xmin=x / w,
                ymin=y / h,
                xmax=(x + bw) / w,
                ymax=(y + bh) / h,
                c=c,
            )
            events.append(
                (
                    t + 3000,
                    2,
                    f"/humans/faces/{face_id}/roi",
                    "hri_msgs/msg/NormalizedRegionOfInterest2D",
                    roi,
                )
            )
    info = bag.msg(
        "audio_common_msgs/msg/AudioInfo",
        channels=1,
        sample_rate=16000,
        sample_format="S16LE",
        bitrate=0,
        coding_format="wave",
    )
    events.append((T0, -1, "/audio/audio_info", "audio_common_msgs/msg/AudioInfo", info))
    for k in range(0, len(s.pcm), BLOCK):
        block = s.pcm[k : k + BLOCK]
        first = T0 + round(k * NS / 16000)
        data = bag.msg(
            "audio_common_msgs/msg/AudioData", data=np.frombuffer(block.tobytes(), np.uint8)
        )
        if stamped_audio:
            events.append(
                (
                    first + 500,
                    3,
                    "/audio/audio_stamped",
                    "audio_common_msgs/msg/AudioDataStamped",
                    bag.msg(
                        "audio_common_msgs/msg/AudioDataStamped",
                        header=bag.header(first),
                        audio=data,
                    ),
                )
            )
        else:  # received as its last sample is in
            events.append(
                (
                    first + round(len(block) * NS / 16000),
                    3,
                    "/audio/audio",
                    "audio_common_msgs/msg/AudioData",
                    data,
                )
            )
    for who, a, b, text in s.utterances:
        topic = f"/humans/voices/{VOICES[who]}/speech"
        for t, inc, fin in ((a, text.split()[0], ""), (b, "", text)):
            t_ns = T0 + round(t * NS)
            events.append(
                (
                    t_ns + 10_000,
                    4,
                    topic,
                    "hri_msgs/msg/LiveSpeech",
                    bag.msg(
                        "hri_msgs/msg/LiveSpeech",
                        header=bag.header(t_ns),
                        incremental=inc,
                        final=fin,
                        confidence=0.9,
                        language="en-US",
                    ),
                )
            )
    for received, _, topic, msgtype, msg in sorted(events, key=lambda e: (e[0], e[1])):
        bag.write(topic, msgtype, received, msg)
    bag.close()
    return path
