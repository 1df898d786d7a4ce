"""Backends: the MuJoCo simulation (`sim`) and a real UR over RTDE (`rtde`)."""
