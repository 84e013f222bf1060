"""The recorder service: the run on the wire, written as a rerun recording."""
