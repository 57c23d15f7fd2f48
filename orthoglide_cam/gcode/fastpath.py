"""Placeholder replaced below."""
class FastPath:
    def __init__(self, interp):
        self.interp = interp
    def try_line(self, text):
        return False
