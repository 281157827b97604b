"""The Fetch skills: IK, pick-and-place plans, the in-process skill planners."""
