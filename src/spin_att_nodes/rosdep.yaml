# rosdep keys that rosdistro's rosdep/python.yaml does not have (checked against ros/rosdistro
# 8468e88, 2026-08-22): pip packages, pinned in ../../requirements.txt. To let rosdep resolve them:
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-spin-att.list
#   rosdep update
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-ppigrf-pip:
  debian:
    pip:
      packages: [ppigrf]
  ubuntu:
    pip:
      packages: [ppigrf]
python3-backports-zstd-pip:
  debian:
    pip:
      packages: [backports.zstd]
  ubuntu:
    pip:
      packages: [backports.zstd]
# llvmlite (numba's code generator, imported for the correlator bank's vector intrinsics): a pip
# key, not checked against rosdistro; the version numba needs is pinned in requirements.txt.
python3-llvmlite-pip:
  debian:
    pip:
      packages: [llvmlite]
  ubuntu:
    pip:
      packages: [llvmlite]
# dask, distributed, pyarrow (the campaign package): pip keys, not checked against rosdistro.
python3-dask-pip:
  debian:
    pip:
      packages: [dask]
  ubuntu:
    pip:
      packages: [dask]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
