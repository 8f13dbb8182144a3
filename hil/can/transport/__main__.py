"""``python -m hil.can.transport SOCKET_PATH`` runs a UDS broker (see ``hil.can.transport.broker``)."""

import sys

from hil.can.transport.broker import main

sys.exit(main())
