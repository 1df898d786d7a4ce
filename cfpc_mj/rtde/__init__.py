"""RTDE: the wire protocol (`protocol`) and a loopback UR controller emulator (`emulator`).

The backend that drives a real UR through ur_rtde lives in `cfpc_mj.backends.rtde`.
"""
