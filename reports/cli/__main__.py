import sys

from mirror_neurons.reports.cli import main

sys.exit(main())
