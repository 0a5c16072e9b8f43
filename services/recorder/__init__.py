"""The recorder service: every topic of the bus into MCAP files (see ``__main__``)."""
