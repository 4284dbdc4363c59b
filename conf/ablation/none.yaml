# The full method, nothing removed.
name: none
