"""`python -m face_retarget.cli`: the same as the `face-retarget` command."""

import sys

from face_retarget.cli import main

# The guard matters: training workers are spawned processes, which import the main module
# again (as __mp_main__); without it each worker would run the whole command once more.
if __name__ == '__main__':
    sys.exit(main())
