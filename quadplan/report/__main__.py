"""`python -m quadplan.report DIR`: rewrite a results directory's tables, summary and figures."""

import sys

from quadplan.report import main

sys.exit(main())
