"""The therapy loop (the paper's Algorithm 1) composed from control/ and policy/.

server/ is the only package that imports both; control/ and policy/ never import each other.
"""
