"""The arm behind one interface: move toward a goal by a time, or stop now."""
