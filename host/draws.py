"""Random draws made a block at a time: the same numbers as one call per row, fewer calls.

    noise = BlockDraws(rng.standard_normal, 9)
    n = noise.next()        # a list of 9 floats: what rng.standard_normal(9) would return now

numpy's ``Generator`` fills an array value after value from its one stream, so ``block`` rows
drawn at once hold, in order, the values of ``block`` calls of ``width`` values each
(tests/test_host_draws.py checks it for the draws the simulator makes). Only for a generator
that nothing else draws from while the block is in use.
"""


class BlockDraws:
    """Rows of ``width`` values from ``draw(count)`` (a numpy Generator method), ``block`` rows
    per call to it."""

    def __init__(self, draw, width, block=256):
        self.draw = draw
        self.width = width
        self.block = block
        self._rows = []
        self._next = 0

    def next(self):
        """The next row, as a list of Python numbers."""
        if self._next >= len(self._rows):
            self._rows = self.draw(self.width * self.block).reshape(self.block, self.width).tolist()
            self._next = 0
        row = self._rows[self._next]
        self._next += 1
        return row
