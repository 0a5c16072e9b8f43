"""The recorder service: every topic of the bus into MCAP files (logic in ``service``, flags in ``__main__``;
the files themselves are :mod:`services.recording`)."""
