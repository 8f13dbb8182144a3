"""``python -m hil.transport SOCKET_PATH`` runs a UDS broker (see ``hil.transport.broker``)."""

import sys

from hil.transport.broker import main

sys.exit(main())
