"""Pure numerical core of vpbi: arrays in, arrays out.

Never imports pydantic, pandas or matplotlib, never prints or writes files (save numba's
cache of the compiled kernels, and the one line _cache_stamp prints where it has nowhere to
keep it).
Units are SI throughout; vertical displacements and forces are positive downward.
"""

# before any kernel is defined: the compiled kernels' cache is stamped with the whole
# package's sources, not each kernel's own file (core/_cache_stamp.py)
from . import _cache_stamp  # noqa: E402,F401
