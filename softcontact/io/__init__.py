"""Readers and writers: motor logs in, parquet tables and pictures out."""
