"""Features built on sessions and storage: replay jobs, delivery orders, demo robot, 3-D view."""
