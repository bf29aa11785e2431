# Read the Docs (as SB3 publishes its docs): the same build as .ci/run's, `sphinx -W` included.
# torch's CPU wheel first, as the README installs it (a plain `pip install` would pull a CUDA build of several GB).
version: 2
build:
  os: ubuntu-24.04
  tools:
    python: "3.11"
  jobs:
    pre_install:
      - pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
python:
  install:
    - method: pip
      path: .
      extra_requirements:
        - docs
sphinx:
  configuration: docs/conf.py
  fail_on_warning: true
