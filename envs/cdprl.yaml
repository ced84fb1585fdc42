# Conda environment for `snakemake --sdm conda` (users who prefer conda). The pinned pip lock
# (requirements.txt, used by `make env` and CI) is the source of truth; this file just installs it.
name: cdprl
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r requirements.txt
      - --no-deps -e ..
