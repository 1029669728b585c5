"""A browser page to choose a preference, watch the agent, and see it on the front."""
