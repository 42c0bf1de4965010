"""Data: the prepared-pair HDF5 format and the dataset preparation steps."""
