"""The setpoint printer, compiled (numba): ``setpoints.format_rows``' fixed-point text from the
columns already scaled to integers, the numpy printer its reference (the same bytes, tested in
tests/test_setpoints.py). Imported only for long streams: numba costs about 0.5 s to load."""
from __future__ import annotations

import numpy as np
from numba import njit

# "00", "01", .. "99": two digits a division (the ASCII codes of pair k at 2k, 2k + 1)
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()
_POWERS = np.array([10 ** k for k in range(20)], np.uint64)    # 10**k


@njit(cache=True, nogil=True, error_model="numpy")
def rows(scaled, decimals, sep, out):
    """Print the rows of ``scaled`` ((columns, n) int64, value = int / 10**decimals[c]) into
    ``out`` (uint8, room for every row at its widest): a '-' where negative, the integer part
    without leading zeros, '.' and decimals[c] digits, ``sep`` between columns and a newline at
    each row's end. Returns the bytes written."""
    pairs, limits = _PAIRS, _POWERS
    ten, hundred, one, two_ = np.uint64(10), np.uint64(100), np.uint64(1), np.uint64(2)
    ncols, n = scaled.shape
    pos = 0
    for r in range(n):
        for c in range(ncols):
            v = scaled[c, r]
            if v < 0:
                out[pos] = 45                      # '-'
                pos += 1
                v = -v
            m = np.uint64(v)                       # unsigned: a division by a constant is a multiply
            d = decimals[c]
            whole = 1                              # digits of the integer part, at least one
            while whole < 19 - d and m >= limits[d + whole]:
                whole += 1
            end = pos + whole + (d + 1 if d else 0)
            q = end - 1
            k = d
            while k >= 2:                          # the decimals, two at a time from the right
                two = (m % hundred) * two_
                m //= hundred
                out[q] = pairs[two + one]
                out[q - 1] = pairs[two]
                q -= 2
                k -= 2
            if k:
                out[q] = pairs[(m % ten) * two_ + one]
                m //= ten
                q -= 1
            if d:
                out[q] = 46                        # '.'
                q -= 1
            k = whole
            while k >= 2:
                two = (m % hundred) * two_
                m //= hundred
                out[q] = pairs[two + one]
                out[q - 1] = pairs[two]
                q -= 2
                k -= 2
            if k:
                out[q] = pairs[(m % ten) * two_ + one]
            out[end] = sep if c < ncols - 1 else 10
            pos = end + 1
    return pos
