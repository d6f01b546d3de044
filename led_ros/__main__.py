"""``python -m led_ros`` is the ``led-ros`` command line."""

import sys

from led_ros.cli import main

sys.exit(main())
