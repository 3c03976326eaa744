"""Scene sources: synthetic offices, S3DIS points, 2D-3D-S meshes, ROS maps, unlabelled scans."""
