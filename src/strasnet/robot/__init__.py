"""The robot as data: its YAML (``config``), forward kinematics (``kinematics``) and camera
projection (``camera``). Conventions in ``docs/robot.md``; import names from their module."""
