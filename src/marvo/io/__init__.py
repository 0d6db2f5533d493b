"""On-disk formats: sequences (EuRoC/ASL + pressure0), TUM RGB-D, TUM trajectories, g2o/TORO, rosbags."""
