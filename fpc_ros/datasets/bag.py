"""rosbag2 conversion with rosbags (no ROS install needed): StereoSequence <-> bag.

Topics (header stamps = dataset stamps; bag log time = the same stamps):
  /stereo/left/image_raw, /stereo/right/image_raw     sensor_msgs/Image mono8 (camera_left_optical, camera_right_optical)
  /stereo/left/camera_info, /stereo/right/camera_info sensor_msgs/CameraInfo, one per image, complete K D R P
  /ground_truth/pose                                  geometry_msgs/PoseStamped of camera_left_optical in 'world'
Bags are rosbag2 metadata version 8 (type_description_hash + ros_distro, QoS as a YAML string):
ros2 bag in Jazzy reads it (Jazzy itself writes 9, whose list-form QoS older distributions
cannot parse). Storage mcap or sqlite3; message definitions and RIHS01 type hashes come from
rosbags' ROS2_JAZZY typestore. Not checked against a ROS install here (none in the venv).
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.typesys import Stores, get_typestore
from tqdm import tqdm

from fpc_ros.core.calibration import CameraCalibration, StereoCalibration
from fpc_ros.core.geometry import R_from_quat, Trajectory, make_T, quat_from_R, quat_problem
from fpc_ros.core.fileio import check_replaceable
from fpc_ros.core.stamps import ns_to_sec_nanosec, stamp_to_ns
from fpc_ros.datasets.base import StereoSequence, log
from fpc_ros.datasets.mcap_safe import SafeWriter as Writer
from fpc_ros.datasets.mcap_safe import check_bag
from fpc_ros.errors import CalibrationError, DatasetError

TOPIC_LEFT = "/stereo/left/image_raw"
TOPIC_RIGHT = "/stereo/right/image_raw"
TOPIC_LEFT_INFO = "/stereo/left/camera_info"
TOPIC_RIGHT_INFO = "/stereo/right/camera_info"
TOPIC_GT = "/ground_truth/pose"
FRAME_LEFT = "camera_left_optical"
FRAME_RIGHT = "camera_right_optical"
FRAME_WORLD = "world"
#: rosbag2 metadata version: read by Jazzy's rosbag2 (0.26) and by older distributions
BAG_VERSION = 8
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MONO8 = ("mono8", "8UC1")

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types
#: the QoS a camera driver offers by default: reliable, volatile, keep last 10
QOS = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, QosTime(0, 0), QosTime(0, 0),
          QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def _header(stamp_ns: int, frame_id: str):
    if stamp_ns < 0:
        raise DatasetError(f"stamp {stamp_ns} ns is negative; ROS time needs stamps >= 0")
    return _T["std_msgs/msg/Header"](
        stamp=_T["builtin_interfaces/msg/Time"](*ns_to_sec_nanosec(stamp_ns)),
        frame_id=frame_id)


def _stamp_ns(header) -> int:
    return stamp_to_ns(header.stamp)


def image_msg(stamp_ns: int, frame_id: str, img: np.ndarray):
    """(H, W) uint8 -> sensor_msgs/Image mono8."""
    h, w = img.shape
    return _T["sensor_msgs/msg/Image"](header=_header(stamp_ns, frame_id), height=h, width=w, encoding="mono8",
                                       is_bigendian=0, step=w, data=np.ascontiguousarray(img).reshape(-1))


#: write_bag(compressed=...): image_transport's 'compressed' formats and their OpenCV extensions
COMPRESSED_FORMATS = {"jpeg": ".jpg", "png": ".png"}


def compressed_image_msg(stamp_ns: int, frame_id: str, img: np.ndarray, fmt: str = "jpeg", jpeg_quality: int = 95):
    """(H, W) uint8 -> sensor_msgs/CompressedImage (jpeg or png, OpenCV), format as image_transport writes it."""
    import cv2
    if fmt not in COMPRESSED_FORMATS:
        raise DatasetError(f"compressed format '{fmt}': expected one of {sorted(COMPRESSED_FORMATS)}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(COMPRESSED_FORMATS[fmt], np.ascontiguousarray(img), params)
    if not ok:
        raise DatasetError(f"{frame_id} at {stamp_ns} ns: OpenCV could not encode the image as {fmt}")
    return _T["sensor_msgs/msg/CompressedImage"](header=_header(stamp_ns, frame_id),
                                                 format=f"mono8; {fmt} compressed mono8", data=buf.reshape(-1))


def camera_info_msg(stamp_ns: int, frame_id: str, cam: CameraCalibration):
    """CameraCalibration -> sensor_msgs/CameraInfo (binning 0, zero ROI: the full image)."""
    roi = _T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _T["sensor_msgs/msg/CameraInfo"](
        header=_header(stamp_ns, frame_id), height=cam.height, width=cam.width,
        distortion_model=cam.distortion_model, d=np.array(cam.D, dtype=np.float64),
        k=np.array(cam.K, dtype=np.float64).reshape(9), r=np.array(cam.R, dtype=np.float64).reshape(9),
        p=np.array(cam.P, dtype=np.float64).reshape(12), binning_x=0, binning_y=0, roi=roi)


def pose_msg(stamp_ns: int, T_world_cam: np.ndarray):
    """(4, 4) -> geometry_msgs/PoseStamped in 'world'."""
    w, x, y, z = quat_from_R(T_world_cam[:3, :3])
    t = T_world_cam[:3, 3]
    pose = _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w)))
    return _T["geometry_msgs/msg/PoseStamped"](header=_header(stamp_ns, FRAME_WORLD), pose=pose)


def write_bag(seq: StereoSequence, out: str | Path, storage: str = "mcap", start: int = 0, count: int | None = None,
              overwrite: bool = False, progress: bool = False, compressed: str | None = None,
              jpeg_quality: int = 95) -> Path:
    """Write frames start .. start+count-1 of ``seq`` as a rosbag2 folder ``out`` (atomically). Returns ``out``.
    ``compressed`` 'jpeg' or 'png': images as sensor_msgs/CompressedImage on <image topic>/compressed."""
    out = Path(out)
    if out.suffix == ".bag":
        raise DatasetError(f"{out}: a rosbag2 bag is a folder, and rosbags' AnyReader reads '*.bag' paths as "
                           f"ROS 1 bag files; expected a name without the .bag suffix (e.g. '{out.stem}')")
    if storage not in STORAGES:
        raise DatasetError(f"storage '{storage}': expected one of {sorted(STORAGES)}")
    a, b = seq.index_range(start, count)
    if a == b:
        raise DatasetError(f"{out}: start={start}, count={count} select no frame of the {len(seq)} in {seq.name}")
    gt = seq.ground_truth_range(start, count)
    gt_at = {} if gt is None else {int(s): T for s, T in zip(gt.stamps_ns, gt.T_world_cam)}
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise DatasetError(f"{out}: output path exists (expected a new path; pass overwrite=True or --overwrite)")
    if overwrite:  # before any work: only a bag (or a folder this project wrote) is ever replaced
        check_replaceable(out, str(out))
    from fpc_ros.core.fileio import check_output_dir
    check_output_dir(out.parent, str(out))
    tmp = Path(tempfile.mkdtemp(prefix=f"{out.name}.tmp-", dir=out.parent))
    try:
        # the bag folder keeps its final name inside tmp so its storage file is named after it
        with Writer(tmp / out.name, version=BAG_VERSION, storage_plugin=STORAGES[storage]) as w:
            add = lambda topic, typ: w.add_connection(topic, typ, typestore=TYPESTORE, offered_qos_profiles=[QOS])
            if compressed is not None and compressed not in COMPRESSED_FORMATS:
                raise DatasetError(f"compressed format '{compressed}': expected one of {sorted(COMPRESSED_FORMATS)}")
            img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
            suffix = "/compressed" if compressed else ""
            c_l, c_r = add(TOPIC_LEFT + suffix, img_type), add(TOPIC_RIGHT + suffix, img_type)
            to_msg = ((lambda s, f, im: compressed_image_msg(s, f, im, compressed, jpeg_quality)) if compressed
                      else image_msg)
            c_li = add(TOPIC_LEFT_INFO, "sensor_msgs/msg/CameraInfo")
            c_ri = add(TOPIC_RIGHT_INFO, "sensor_msgs/msg/CameraInfo")
            c_gt = add(TOPIC_GT, "geometry_msgs/msg/PoseStamped") if gt is not None else None
            ser = TYPESTORE.serialize_cdr
            for s, left, right in tqdm(seq.frames(a, b - a), total=b - a, disable=not progress, unit="frame",
                                       desc=f"bag {out.name}"):
                w.write(c_l, s, ser(to_msg(s, FRAME_LEFT, left), img_type))
                w.write(c_r, s, ser(to_msg(s, FRAME_RIGHT, right), img_type))
                w.write(c_li, s, ser(camera_info_msg(s, FRAME_LEFT, seq.calib.left), "sensor_msgs/msg/CameraInfo"))
                w.write(c_ri, s, ser(camera_info_msg(s, FRAME_RIGHT, seq.calib.right), "sensor_msgs/msg/CameraInfo"))
                if s in gt_at:
                    w.write(c_gt, s, ser(pose_msg(s, gt_at[s]), "geometry_msgs/msg/PoseStamped"))
        if out.exists() or out.is_symlink():
            shutil.rmtree(out) if out.is_dir() and not out.is_symlink() else out.unlink()
        os.rename(tmp / out.name, out)
        tmp.rmdir()
    except OSError as e:  # full or read-only disk mid-write: nothing half-written is left behind
        shutil.rmtree(tmp, ignore_errors=True)
        raise DatasetError(f"{out}: cannot write the bag: {e.strerror or e} (nothing was left at {out})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# --- reading ------------------------------------------------------------------------------------
def camera_from_info(msg, topic: str, name: str) -> CameraCalibration:
    """sensor_msgs/CameraInfo -> CameraCalibration; a DatasetError naming the topic when unusable."""
    try:
        return CameraCalibration(int(msg.width), int(msg.height), np.asarray(msg.k).reshape(3, 3),
                                 np.asarray(msg.d, dtype=np.float64), str(msg.distortion_model),
                                 np.asarray(msg.r).reshape(3, 3), np.asarray(msg.p).reshape(3, 4), name)
    except (CalibrationError, ValueError) as e:
        raise DatasetError(f"{topic}: camera_info is not a usable calibration: {e}") from None


#: the CameraInfo fields that define a calibration, in the order a change is reported
CAMERA_INFO_FIELDS = ("width", "height", "distortion_model", "d", "k", "r", "p", "binning_x", "binning_y")


def camera_info_change(old, new) -> str:
    """'' when two CameraInfo messages hold the same calibration, else the first field that differs
    ('d[0] -0.28 -> 50'); exact comparison, as the live node's change detection."""
    for f in CAMERA_INFO_FIELDS:
        a, b = getattr(old, f), getattr(new, f)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
            if a.shape != b.shape:
                return f"{f}: {a.size} values -> {b.size}"
            diff = np.flatnonzero(a != b)
            if diff.size:
                k = int(diff[0])
                return f"{f}[{k}]: {a[k]:.9g} -> {b[k]:.9g}"
        elif a != b:
            return f"{f}: {a!r} -> {b!r}"
    ro, rn = old.roi, new.roi
    roi = lambda r: (r.x_offset, r.y_offset, r.width, r.height, r.do_rectify)
    return "" if roi(ro) == roi(rn) else f"roi: {roi(ro)} -> {roi(rn)}"


def image_from_msg(msg, topic: str) -> np.ndarray:
    """sensor_msgs/Image mono8 -> (H, W) uint8 (a copy)."""
    if msg.encoding not in MONO8:
        raise DatasetError(f"{topic}: image encoding '{msg.encoding}' at stamp {_stamp_ns(msg.header)} ns; "
                           f"expected mono8")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(memoryview(msg.data), dtype=np.uint8)
    if step < w or data.size < h * step:
        raise DatasetError(f"{topic}: image at stamp {_stamp_ns(msg.header)} ns holds {data.size} bytes, "
                           f"expected height*step = {h}*{step} with step >= width {w}")
    return data[:h * step].reshape(h, step)[:, :w].copy()


def open_bag(path) -> Reader:
    """Open a rosbag2 folder (or the .mcap/.db3 inside one) for reading; every failure is a DatasetError
    naming the bag (fpc_replay, fpc_eval and read_bag_sequence all open bags here)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: bag not found")
    if path.is_file():
        if path.suffix in (".mcap", ".db3") and (path.parent / "metadata.yaml").is_file():
            path = path.parent
        else:
            raise DatasetError(f"{path}: a rosbag2 bag is a folder with metadata.yaml; give that folder "
                               f"(a lone .mcap/.db3 without metadata.yaml cannot be played)")
    if not (path / "metadata.yaml").is_file():
        hint = (f"; a recording cut off by a kill or power loss: fpc_record --recover {path}"
                if any(path.glob("*.mcap")) else " (not a rosbag2 bag folder)")
        raise DatasetError(f"{path}: missing metadata.yaml{hint}")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as e:  # noqa: BLE001 - ReaderError, OSError, struct/zstd errors on a broken file
        raise DatasetError(f"{path}: cannot open as a rosbag2 bag: "
                           f"{bag_problem(path) or f'{type(e).__name__}: {e}'}") from None
    return reader


def bag_problem(path) -> str:
    """The first torn or corrupt chunk of a bag's MCAP file, named ('' when none is found)."""
    try:
        return check_bag(path)
    except Exception as e:  # noqa: BLE001 - the scan itself met a broken file
        return f"{type(e).__name__}: {e}"


def read_messages(reader: Reader, bag, conns, start: int | None = None, stop: int | None = None):
    """reader.messages(conns, start, stop) as (connection, stamp_ns, raw bytes); a torn or corrupt
    chunk becomes a DatasetError naming it."""
    it = reader.messages(connections=conns, start=start, stop=stop)
    n = 0
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as e:  # noqa: BLE001 - CRC mismatch, zstd, struct errors on broken bytes
            raise DatasetError(f"{bag}: corrupt bag data after {n} messages: "
                               f"{bag_problem(bag) or f'{type(e).__name__}: {e}'}") from None
        n += 1
        yield item


def _deserialize(raw, conn):
    try:
        return TYPESTORE.deserialize_cdr(raw, conn.msgtype)
    except Exception as e:  # noqa: BLE001 - a message whose bytes do not decode as its type
        raise DatasetError(f"bag topic {conn.topic}: a message does not decode as {conn.msgtype} "
                           f"({type(e).__name__}: {e})") from None


def stamp_notes(stamps_ns, where: str, jump_factor: float = 5.0) -> tuple[list[str], str]:
    """Reports on header stamps in arrival order: (notes on duplicates and forward jumps beyond
    ``jump_factor`` x the median interval, the first backwards step as text or '')."""
    s = np.asarray(stamps_ns, dtype=np.int64)
    notes, back = [], ""
    if s.size < 2:
        return notes, back
    d = np.diff(s)
    b = np.flatnonzero(d < 0)
    if b.size:
        k = int(b[0]) + 1
        back = (f"{where}: header stamps go back {b.size} time(s) (first at message {k}: {int(s[k])} ns after "
                f"{int(s[k - 1])} ns)")
    u, c = np.unique(s, return_counts=True)
    if (c > 1).any():
        notes.append(f"{where}: {int((c - 1).sum())} messages repeat a stamp (first {int(u[c > 1][0])} ns); "
                     "one image per stamp is used")
    g = np.diff(u)
    med = float(np.median(g)) if g.size else 0.0
    j = np.flatnonzero(g > jump_factor * med) if med > 0 else np.array([], int)
    if j.size:
        k = int(j[0])
        notes.append(f"{where}: {j.size} time jump(s) over {jump_factor:g}x the median frame interval "
                     f"{med / 1e6:.1f} ms (first {int(u[k])} -> {int(u[k + 1])} ns, {g[k] / 1e9:.3f} s)")
    return notes, back


def _conns(reader: Reader, bag: Path, topic: str, required: bool = True):
    c = [x for x in reader.connections if x.topic == topic]
    if required and not c:
        raise DatasetError(f"{bag}: topic {topic} not found (expected {TOPIC_LEFT}, {TOPIC_RIGHT}, "
                           f"{TOPIC_LEFT_INFO}, {TOPIC_RIGHT_INFO})")
    return c


def read_bag_sequence(bag: str | Path, name: str | None = None) -> StereoSequence:
    """Read a bag with the topics write_bag writes into a StereoSequence (images loaded lazily).

    Frames are the header stamps present on both image topics; the calibration is the first
    camera_info of each side; ground truth is kept at frame stamps. Unpaired images are reported.
    A camera_info that differs from its side's first one ends the sequence at its stamp: the frames
    from there on are left out, with a warning naming the stamp and the field (``skipped``).
    """
    bag = Path(bag)
    reader = open_bag(bag)
    try:
        cl, cr = _conns(reader, bag, TOPIC_LEFT), _conns(reader, bag, TOPIC_RIGHT)
        cli, cri = _conns(reader, bag, TOPIC_LEFT_INFO), _conns(reader, bag, TOPIC_RIGHT_INFO)
        cgt = _conns(reader, bag, TOPIC_GT, required=False)
        info, left_s, right_s, gt = {}, [], [], {}
        changes = {}  # topic -> (stamp_ns, what changed) of its first camera_info unlike its first one
        for conn, _t, raw in read_messages(reader, bag, cl + cr + cli + cri + cgt):
            if conn.topic in (TOPIC_LEFT_INFO, TOPIC_RIGHT_INFO):
                msg = _deserialize(raw, conn)
                if conn.topic not in info:
                    info[conn.topic] = msg
                elif conn.topic not in changes:
                    what = camera_info_change(info[conn.topic], msg)
                    if what:
                        changes[conn.topic] = (_stamp_ns(msg.header), what)
                continue
            msg = _deserialize(raw, conn)
            s = _stamp_ns(msg.header)
            if conn.topic == TOPIC_LEFT:
                left_s.append(s)
            elif conn.topic == TOPIC_RIGHT:
                right_s.append(s)
            else:
                p, q = msg.pose.position, msg.pose.orientation
                why = quat_problem([q.w, q.x, q.y, q.z])
                if why or not np.all(np.isfinite([p.x, p.y, p.z])):
                    raise DatasetError(f"{bag}: {TOPIC_GT} at stamp {s} ns: "
                                       f"{why or f'position {[p.x, p.y, p.z]} is not finite'}")
                gt[s] = make_T(R_from_quat([q.w, q.x, q.y, q.z]), [p.x, p.y, p.z])
    finally:
        reader.close()
    for topic in (TOPIC_LEFT_INFO, TOPIC_RIGHT_INFO):
        if topic not in info:
            raise DatasetError(f"{bag}: topic {topic} has no messages (expected one camera_info per image)")
    try:
        calib = StereoCalibration(camera_from_info(info[TOPIC_LEFT_INFO], TOPIC_LEFT_INFO, "left"),
                                  camera_from_info(info[TOPIC_RIGHT_INFO], TOPIC_RIGHT_INFO, "right"))
    except CalibrationError as e:
        raise DatasetError(f"{bag}: {TOPIC_LEFT_INFO} and {TOPIC_RIGHT_INFO} do not form a stereo pair: {e}") from None

    skipped = []
    for topic, st in ((TOPIC_LEFT, left_s), (TOPIC_RIGHT, right_s)):
        notes, back = stamp_notes(st, f"{bag}: {topic}")
        if back:
            raise DatasetError(f"{back}; the frames cannot be put in one time order (a looped or restarted "
                               "recording?): cut the bag into its parts")
        skipped += notes
    ls, rs = set(left_s), set(right_s)
    for topic, only in ((TOPIC_LEFT, ls - rs), (TOPIC_RIGHT, rs - ls)):
        if only:
            skipped.append(f"{bag}: {len(only)} {topic} images have no partner at the same stamp (first "
                           f"{min(only)} ns); skipped")
    stamps = np.array(sorted(ls & rs), dtype=np.int64)
    if changes:
        topic, (at, what) = min(changes.items(), key=lambda kv: kv[1][0])
        n_out = int((stamps >= at).sum())
        skipped.append(f"{bag}: {topic} changes at stamp {at} ns ({what}); a sequence has one calibration, so the "
                       f"{n_out} frames from that stamp on are left out (the live node re-initialises there with "
                       f"the new calibration); to evaluate them, cut the bag at {at} ns")
        stamps = stamps[stamps < at]
    if stamps.size == 0:
        raise DatasetError(f"{bag}: no stamp has both a {TOPIC_LEFT} and a {TOPIC_RIGHT} image"
                           + (" before the camera_info change" if changes else ""))
    gt_s = np.array([s for s in stamps if int(s) in gt], dtype=np.int64)
    ground_truth = None
    if gt:
        ground_truth = Trajectory(gt_s, np.array([gt[int(s)] for s in gt_s]).reshape(-1, 4, 4))
        if len(gt_s) < len(gt):
            skipped.append(f"{bag}: {len(gt) - len(gt_s)} {TOPIC_GT} poses are not at image stamps; ignored")
    for s in skipped:
        log.warning(s)

    def iter_pairs(start: int, stop: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        want = {int(s): k for k, s in enumerate(stamps[start:stop], start)}
        ready: dict[int, list] = {}
        nxt = start
        r = open_bag(bag)
        try:
            for conn, _t, raw in read_messages(r, bag, [c for c in r.connections if c.topic in (TOPIC_LEFT, TOPIC_RIGHT)]):
                msg = _deserialize(raw, conn)
                k = want.get(_stamp_ns(msg.header))
                if k is None:
                    continue
                slot = ready.setdefault(k, [None, None])
                slot[0 if conn.topic == TOPIC_LEFT else 1] = image_from_msg(msg, conn.topic)
                while nxt in ready and ready[nxt][0] is not None and ready[nxt][1] is not None:
                    yield tuple(ready.pop(nxt))
                    nxt += 1
                if nxt >= stop:
                    return
        finally:
            r.close()

    return StereoSequence(name or bag.name, calib, stamps, ground_truth, skipped, iter_pairs=iter_pairs)
