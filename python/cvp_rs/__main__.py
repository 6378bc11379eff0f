import sys

from .cli import main

# Guarded: the batch's worker processes are spawned, and spawning re-imports the parent's
# __main__ module (`python -m cvp_rs batch ...`) under another name.
if __name__ == "__main__":
    sys.exit(main())
