"""Database operations the routes and the session manager call (one module per concept).

Functions take an open ``sqlalchemy.orm.Session`` first. Functions documented as
"commits" end their own transaction; the others leave committing to the caller.
"""
