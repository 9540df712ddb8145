"""``nidaqmx.errors`` of the stand-in."""


class DaqError(Exception):
    def __init__(self, message, error_code, task_name=""):
        super().__init__(message)
        self.error_code = error_code
