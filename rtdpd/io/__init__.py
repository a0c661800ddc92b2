"""Adapters to the outside world: the gripper backends, and (to come) the vehicle link,
power sensors, flight log and control socket."""
