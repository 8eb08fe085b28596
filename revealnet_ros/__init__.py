"""The RevealNet ROS 2 node and the offline bag replay (thin shells over revealnet_core)."""
