"""ROS-free reading of the bags the stack records, shared by training and analysis.

- :mod:`.source`: the files of a bag (rosbag2 directory with splits, splits left open by a
  killed recorder, bare ``.mcap``), raw messages, truncation recovery (:class:`ReadNotes`),
  errors ``BagError`` / ``MissingTopicError`` / ``UnknownTypeError`` (all ``ValueError``);
- :mod:`.cdr_fast`: hand-written CDR decoders for the control-rate types;
- :mod:`.reader`: typed decoding of the contract topics, :func:`read_bag` for seam analysis;
- :mod:`.streams`: per-topic receive-time series (:func:`read_streams`) for training;
- :mod:`.images`: ``sensor_msgs/Image`` -> uint8 RGB;
- :mod:`.episodes`: cutting a recording into episodes at ``/episode`` events, seams -> ticks.

Imports numpy, ``mcap`` / ``mcap_ros2``, ``yaml`` (rosbag2 ``metadata.yaml``) and
:mod:`vla_contracts` only.
"""
