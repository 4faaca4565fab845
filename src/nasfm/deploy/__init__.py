"""Deployment: portable models (ONNX), the transport-free controller core, ROS 1 nodes, bags.

The core (:mod:`.core`, with its parts in :mod:`.chain`, its input checks and reports in
:mod:`.guard`, and what a deployed model must be in :mod:`.modelcheck`) knows no transport:
a node for any middleware is wiring around ``observe_drone`` / ``observe_person`` /
``command`` / ``watchdog`` / ``pause`` / ``pop_reports``; whatever it is given, every command
it returns is finite and within the vehicle's limits.

Import edges: :mod:`.runtime`, :mod:`.core`, :mod:`.chain`, :mod:`.guard` and
:mod:`.modelcheck` need numpy and onnxruntime only (no torch, no scikit-learn, no ``onnx``:
``pip install nasfm[deploy]``); :mod:`.onnx` (the exporter) needs the training stack and
``onnx``; :mod:`.ros`, :mod:`.ros_controller` and :mod:`.ros_sim` need ROS 1's ``rospy``
(Debian packages); :mod:`.bag` needs ``rosbags``.
"""
