"""hil: joins plant and controller, in rooms: can (bus contract), core (shared loop parts), nodes, logs, rig, studies, cli."""
