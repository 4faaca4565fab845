"""Deployment: portable models (ONNX), the transport-free controller core, ROS 1 and ROS 2
nodes, bags.

The core (:mod:`.core`, with its parts in :mod:`.chain`, its input checks and reports in
:mod:`.guard`; the models it runs come from the one model-folder reader,
:class:`~nasfm.learn.modelset.ModelSet`, ``.onnx`` or ``.npz``, checked by
:mod:`nasfm.learn.modelcheck`) knows no transport:
a node for any middleware is wiring around ``observe_drone`` / ``observe_person`` /
``command`` / ``watchdog`` / ``pause`` / ``pop_reports``; whatever it is given, every command
it returns is finite and within the vehicle's limits.

What ROS 1 and ROS 2 share is written once, without ROS: the nodes' parameters and topics,
their checks, ``--help`` and the start-up block (:mod:`.node_params`), what the nodes do
with each message and the simulator's episode (:mod:`.node_logic`), and the messages'
conversions (:mod:`.rosmsg`). The edges are wiring: ROS 1 in :mod:`.ros`,
:mod:`.ros_controller`, :mod:`.ros_sim`; ROS 2 in :mod:`.ros2` (QoS, declared parameters),
:mod:`.ros2_controller`, :mod:`.ros2_sim` (and ``nasfm ros2 run``: both nodes in one process).

Import edges: :mod:`.core`, :mod:`.chain`, :mod:`.guard`, :mod:`.node_params`,
:mod:`.node_logic` and :mod:`.rosmsg` need numpy, and onnxruntime for ``.onnx`` model folders
(no torch, no scikit-learn, no ``onnx``: ``pip install nasfm[deploy]``);
:mod:`.onnx` (the exporter) needs the training stack and ``onnx``; :mod:`.ros`,
:mod:`.ros_controller` and :mod:`.ros_sim` need ROS 1's ``rospy`` (Debian packages);
:mod:`.ros2`, :mod:`.ros2_controller` and :mod:`.ros2_sim` need ROS 2's ``rclpy``
(``pip install nasfm[ros2]``); the two never share a process (their message packages have the
same names); :mod:`.bag` (export: ROS 1 ``.bag``, ROS 2 rosbag2 in MCAP ``.mcap``) and
:mod:`.bag_read` (import, the commands as the controller publishes them) need ``rosbags``.
"""
