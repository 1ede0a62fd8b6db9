"""`python -m quadplan.outputs.report DIR`: rewrite a results directory's tables, summary and figures."""

import sys

from quadplan.outputs.report import main

sys.exit(main())
