"""`python -m face_retarget.cli`: the same as the `face-retarget` command."""

import sys

from face_retarget.cli import main

sys.exit(main())
