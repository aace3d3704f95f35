"""Pure numerical core of vpbi: arrays in, arrays out.

Never imports pydantic, pandas or matplotlib, never prints or writes files.
Units are SI throughout; vertical displacements and forces are positive downward.
"""
