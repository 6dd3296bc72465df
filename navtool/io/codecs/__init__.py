"""Message encodings: the ROS type store, ROS message construction, numpy CDR codecs."""
