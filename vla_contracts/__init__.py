"""vla_contracts: the contracts that the policy, the drivers and the ROS stack share.

Chunk layout and channel conventions (:mod:`.chunk_spec`), pose / target types
(:mod:`.poses`), the one implementation of the per-step EE delta math (:mod:`.deltas`,
:mod:`.rotations`), the stack's topic names (:mod:`.topics`) and ROS-free reading of the bags
the stack records (:mod:`.bags`). It imports none of ``policy_server``, ``robot_drivers`` or
``hermite_vla_ros``, and no torch and no ROS: numpy and scipy for the math, ``mcap`` /
``mcap_ros2`` for the bags (docs/design.md, "Layering").
"""
