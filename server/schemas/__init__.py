"""API schemas (pydantic, the HTTP edge only): ``XCreate`` in, ``XPublic``/``XsPublic`` out."""
