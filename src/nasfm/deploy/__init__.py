"""Deployment: portable models (ONNX), the transport-free controller core, ROS 1 nodes, bags.

Import edges: :mod:`.runtime` and :mod:`.core` need numpy and onnxruntime only (no torch, no
scikit-learn: ``pip install nasfm[deploy]``); :mod:`.onnx` (the exporter) needs the training
stack and ``onnx``; :mod:`.ros`, :mod:`.ros_controller` and :mod:`.ros_sim` need ROS 1's
``rospy`` (Debian packages); :mod:`.bag` needs ``rosbags``.
"""
