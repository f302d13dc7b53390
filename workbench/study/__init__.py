"""Studies over many captures: parameter sensitivity (on dask.distributed) and calibration."""
