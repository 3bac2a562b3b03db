# For conda users: `conda env create -f environment.yml && conda activate fruitapp`.
# pip installs the package itself with its extras; torch comes from PyPI as the CPU build.
# Then, for the HOTA metric: `pip install --no-deps trackeval==1.3.0` (its opencv-python pin clashes
# with opencv-python-headless).
name: fruitapp
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - -e .[app,dev]
