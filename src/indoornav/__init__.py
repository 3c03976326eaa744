"""indoornav: imitation-learning data and navigation policies from indoor 3D scans.

The package holds all the logic; the Snakemake workflow under ``workflow/`` only
adapts rule inputs and outputs to these functions. Nothing here imports snakemake.
"""

__version__ = "0.1.0"
