"""MuJoCo stand-in: Franka / 6-DoF / dual-arm scenes, differential IK, cameras, task stages."""
