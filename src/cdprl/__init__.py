"""cdprl: deep-RL compensated motion control and position estimation for cable-driven parallel robots.

An end-to-end reproduction of Chen, Kim, Ko, Kim as a Snakemake workflow over this package.
"""

__version__ = "0.1.0"
