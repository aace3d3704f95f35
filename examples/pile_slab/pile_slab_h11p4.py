"""pile_slab.py with a 11.4 m pier height (Xu et al. 2025, section 4.1): vpbi caches a
script's results by its own content, so each pier height is a script of its own."""

import runpy
from pathlib import Path

runpy.run_path(str(Path(__file__).with_name("pile_slab.py")),
               init_globals={"PIER_HEIGHT": 11.4})
