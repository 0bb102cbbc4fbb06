"""Shape measures shared by the lab's success checks and the planner's offline judge."""
