"""Errors of the bus runtime."""


class BusError(RuntimeError):
    """Anything that stops a process from joining or using the bus. Its message is one line."""


class RouterUnreachableError(BusError):
    pass


class EndpointInUseError(BusError):
    pass
