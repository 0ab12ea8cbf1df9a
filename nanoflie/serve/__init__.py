"""``nanoflie serve``: simulated Crazyflies for cflib and cfclient, with their side streams."""
