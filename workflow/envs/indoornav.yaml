# The software of every rule, for `snakemake --software-deployment-method conda`.
# The default set-up (`make run`) uses the project's .venv instead; both install the same
# package. pip paths are relative to this file: ../.. is the repository root.
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - -e ../..
