"""Taking trained policies out of the simulator.

- ``deploy.export``: a run or shipped model -> ``uav.onnx``, ``ugv.onnx``, ``manifest.json``
  (imports torch: runs on the training machine);
- ``deploy.sitl``: the mine world as two PX4-style MAVLink vehicles over UDP;
- ``deploy.fly``: the companion-computer bridge (onnxruntime + pymavlink, no torch).

Nothing is imported here, so ``python -m deploy.fly`` never loads torch.
"""
