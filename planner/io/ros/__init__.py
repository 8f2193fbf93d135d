"""ROS 1 / ROS 2 recordings in: bags → the live planner's frames, and a bag as a sequence.

`BagSource` reads a ROS 1 ``.bag`` file or a ROS 2 bag (its folder with ``metadata.yaml``, or its
``.db3`` / ``.mcap`` file: sqlite3 and mcap storage) through ``rosbags.highlevel.AnyReader`` and
serves `planner.perception.live_planner.SensorFrame`s at a fixed rate, each with a `FrameReport`.

Sensors. Per sensor one topic: ``sensor_msgs/PointCloud2`` (x, y, z float32 or float64 fields at
any offsets and point_step, organised or not, either endianness; NaN and (0, 0, 0) "no return"
points dropped) or a ``sensor_msgs/Image`` depth image (``16UC1``/``mono16`` in mm, ``32FC1`` in
m; NaN/negative = no return) with its ``sensor_msgs/CameraInfo`` (intrinsics from K, width,
height; the first message is used). Without ``topics`` the bag's topics are discovered: every
PointCloud2 topic whose frame is not the world frame, every Image topic with a depth encoding
(where one frame has several, those whose name contains "depth"); a frame with both a depth image
and a cloud keeps the depth image. The depth image's CameraInfo is ``<image's namespace>/
camera_info`` (ROS's convention), else the CameraInfo topic of the same frame. A sensor is named
after its message frame id ("/" → "_": its name is part of file names) unless named in
``topics``. Cloud sensors get Kinect V2 intrinsics (`planner.cell.scene_spec.Sensor` defaults): the planner
renders their clouds into depth images with them.

The message's frame must be the sensor's optical frame (z along the view, x right, y down: ROS's
``*_optical_frame``); a cloud sensor's clouds are served in the world frame, float32, and the
live labeller takes their points as already fused (as a built scene's clouds): a raw driver
cloud's stray points count as seen. Depth images are served as the bag holds them (uint16 mm or
float32 m); the labeller fuses their back-projections itself.

Extrinsics. The sensor pose (world ← frame id) and the robot base pose (world ← ``base_frame``,
default ``base_link``) are composed up the tf tree of ``/tf_static`` and ``/tf``
(``tf2_msgs/TFMessage``) to the world frame the user names, or come from a calibration file, or
both: a calibration entry replaces whatever tf says about that frame and the frames below it
compose onto it. A ``/tf`` edge takes its value at the first frame (the last message at or before
it, else the first); the cell's sensors are fixed, so a sensor chain that moves by more than
5 mm or 0.5° over the recording is reported in `BagSource.warnings`. No base frame in the tree:
the cell spec's base pose is kept (and said in the warnings).

Calibration file (JSON): one object, frame id → 4×4 rigid transform world ← frame (nested lists,
row-major, metres), e.g. ``{"kinect_1_rgb_optical_frame": [[1,0,0,0.9],[0,1,0,0.7],[0,0,1,1.3],
[0,0,0,1]], "base_link": [...]}``. Leading "/" of frame ids are ignored (tf1's "/world").

The arm. A ``sensor_msgs/JointState`` topic (``joints_topic``, default ``/joint_states`` where
the bag has it) gives each frame the UR10's configuration while the sensors captured
(`planner.perception.live_planner.SensorFrame.arm_joints`, URDF order; a joint name matches with a prefix too, e.g.
``ur10_elbow_joint``; other joints are ignored), linear between the messages around the frame's
time, none beyond them by more than the tolerance. The live planner takes the arm's own points out
of the watch region with it (`planner.cell.arm_clearance.near_arm`): without it a moving arm reads as an
occluder coming, and a parked one as an obstacle of every sweep.

Synchronisation. Message time = its header stamp (the bag's receive time where the stamp is 0).
Frames are laid every 1/rate_hz s over the span where every sensor has messages: from the latest
first message to the earliest last one (plus the tolerance, for sensors a few ms apart); frame k
takes, from each sensor, the message nearest its time if within ``tolerance_s`` (default half a
period; a tie goes to the earlier message). A sensor with none is *dropped* at that frame; a
sensor whose nearest message is the one the previous frame served is *stale* (no newer message
was nearer). Sensors whose stamps never overlap are an error.

A frame without a fresh message from every sensor is *held*, never skipped: each sensor without
one (dropped or stale) serves its last message again — the one the previous frame served; at
frame 0, its latest message at or before the frame's time (there is one: frames start at the
latest first message). Every frame therefore has data of every sensor and the frames stay evenly
spaced: the live tracker's clock is the frame count (`planner.tracking.live_tracker`), so skipping a frame
would shift time, and a frame with a sensor's data missing would read as that sensor seeing
nothing (no occluder). `FrameReport.held` names the held sensors per frame (its ``offsets`` give
the held data's age) and `BagSource.warnings` says how many frames held data. This one rule
(`hold`) serves every reader of a bag: ``dnbv track --bag`` (offline, ``--policy``, ``--live``),
``dnbv serve --bag`` and ``dnbv import-bag``.

Depth units. The first depth image of each sensor with at least
`planner.perception.projective_labeller.DEPTH_CHECK_MIN_PIXELS` valid pixels is checked against the sensor's range
(`planner.perception.projective_labeller.check_depth_range`): most of them outside it is an InputError naming the
topic, the encoding's unit and the depths seen (a 16UC1 image not in mm). A unit error is in every
image; a later one mostly out of range (a hand over the lens) is no error.

Reading is streaming: construction reads the bag once for the messages' stamps (their headers;
no data is kept) and the tf tree, ``frames()`` / iteration read it once more and decode only the
messages a frame uses, holding only those not yet served (memory does not grow with the bag's
length); ``frame(k)`` fetches frame k's messages by their log time.

Bad input — a missing topic, an unknown frame id, a PointCloud2 without x, y, z, a truncated or
corrupt file, sensors whose stamps never overlap, a world frame not connected to a sensor —
raises `planner.base.errors.InputError`, one line naming the topic, frame or file.

The cell. `BagSource.cell_scene(template)`: the bag's sensors (and base pose, where the bag has
the base frame) in the template's cell — target, table normal, dome, workcell, voxel size, camera
mount, forced occlusions of a ``dnbv-scene/1`` spec (`load_cell_template`; its sensors and clouds
are ignored) or, without one, the demo workcell's (`default_cell`, `planner.io.synth.kinect_simulator.demo_scene`'s
geometry: built without its clouds' cost).

`import_bag` writes a bag as a dnbv sequence folder readable by
`planner.io.datasets.load_sequence_dir`, through a temporary folder renamed at the end:
``frame_NNNN/scene.json`` (``dnbv-scene/1``, notes: frame, stamp, dropped, stale, held, arm_joints, and
``cell``: the cell spec used) with per-sensor
``cloud_<sensor>.ply`` and ``depth_<sensor>.png`` + ``notes.depth_images`` by
`planner.io.dataset_build.write_capture` (the datasets' writer) — a cloud sensor's PLY is its points in
the workcell; a depth sensor's PNG is its image in mm and its PLY its back-projection fused as
the live raycast labeller fuses it — and ``sequence.json`` (``dnbv-sequence/1``: rate_hz,
frames; notes: the bag, sensors and topics, stamps, the per-frame report of offsets, dropped,
stale and held sensors, warnings). Every frame has every sensor's data (held where not fresh,
above); a frame with no point inside the workcell is left out (and marked "skipped" in the
report). `dnbv import-bag` runs it. The tests and benchmarks write their bags with ``tests/bag_writer.py``.
"""
