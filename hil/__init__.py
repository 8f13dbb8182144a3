"""hil: joins plant and controller — closed loop, CAN protocol, nodes, runs, MCAP logging, reports, CLI."""
