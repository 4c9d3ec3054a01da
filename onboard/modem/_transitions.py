"""The modem session's state machines as tables: (state, input) -> next state.

Three small machines run side by side in `ModemSession`: the link (handshake and readiness), the transmit cycle and
the receive assembler. Each table below is the whole machine; the session looks every transition up here, so a pair
that is missing is either a bug of ours (`LocalProtocolError`) or, for modem input, an unexpected line that is
counted and ignored. The sequences are those of the Micro-Modem 2 User's Guide (UG) as digested in
`../shared/docs/micromodem-protocol.md` §4 (flows A-C, G) and Goby3's MMDriver.
"""

from __future__ import annotations

import enum

from .errors import LocalProtocolError


# --- the link: connect, handshake, ready (UG flow G; Goby startup) -------------------------------------------------


class Link(enum.Enum):
    """The link machine's states (LINK_TRANSITIONS)."""

    DISCONNECTED = "disconnected"  # no port
    HANDSHAKE = "handshake"  # running HANDSHAKE_STEPS; data requests wait in the queue
    READY = "ready"  # data cycles and keep-alives run
    FAULT = "fault"  # the modem's SRC is not ours: nothing is transmitted


class LinkInput(enum.Enum):
    CONNECTED = "port opened"
    HANDSHAKE_DONE = "last handshake step answered"
    STEP_FAILED = "a handshake step failed after its retries (back off, start again)"
    SRC_MISMATCH = "$CACFG,SRC,<other id>"
    MODEM_REBOOTED = "$CAREV,<time>,INIT,<revision>"
    NOT_RESPONDING = "several commands in a row got no answer"
    DISCONNECTED = "port lost or closed"


LINK_TRANSITIONS: dict[tuple[Link, LinkInput], Link] = {
    (Link.DISCONNECTED, LinkInput.CONNECTED): Link.HANDSHAKE,
    (Link.HANDSHAKE, LinkInput.HANDSHAKE_DONE): Link.READY,
    (Link.HANDSHAKE, LinkInput.STEP_FAILED): Link.HANDSHAKE,
    (Link.HANDSHAKE, LinkInput.SRC_MISMATCH): Link.FAULT,
    (Link.HANDSHAKE, LinkInput.MODEM_REBOOTED): Link.HANDSHAKE,
    (Link.HANDSHAKE, LinkInput.NOT_RESPONDING): Link.HANDSHAKE,
    (Link.READY, LinkInput.MODEM_REBOOTED): Link.HANDSHAKE,
    (Link.READY, LinkInput.NOT_RESPONDING): Link.HANDSHAKE,
    (Link.FAULT, LinkInput.MODEM_REBOOTED): Link.HANDSHAKE,  # someone may have fixed the modem's SRC
    (Link.HANDSHAKE, LinkInput.DISCONNECTED): Link.DISCONNECTED,
    (Link.READY, LinkInput.DISCONNECTED): Link.DISCONNECTED,
    (Link.FAULT, LinkInput.DISCONNECTED): Link.DISCONNECTED,
    (Link.DISCONNECTED, LinkInput.DISCONNECTED): Link.DISCONNECTED,
}

# The handshake, in order: (step, command written, reply that completes it). A reply of the right sentence with other
# content is an echo mismatch (retried). Hwsim sends $CAREV only at boot, so nothing here depends on hearing one:
# the revision is taken from any $CAREV (boot, the optional reboot, or after cycles when REV=1).
HANDSHAKE_STEPS: tuple[tuple[str, str, str], ...] = (
    ("reboot", "$CCMSC,<id>,<id>,0  (only with reboot_on_start)", "$CAREV (or $CAMSC first); $CAERR = unsupported, skipped"),
    ("configure", "$CCCFG,<name>,<value>  (each configured NVRAM item)", "$CACFG,<name>,<value>"),
    ("check_src", "$CCCFQ,SRC", "$CACFG,SRC,<id>; another id -> SRC_MISMATCH"),
    ("clock_status", "$CCTMQ,0", "$CATMQ,<time>,<clock source>,<pps source>"),
)


# --- transmitting one data cycle (UG flows A and B; UG p.16-18) ----------------------------------------------------


class Tx(enum.Enum):
    """The transmit machine's states (TX_TRANSITIONS): one data cycle at a time."""

    IDLE = "idle"
    CYCLE_SENT = "$CCCYC written, waiting for its $CACYC echo"
    SERVING_DATA = "answering $CADRQ with $CCTXD"
    ON_AIR = "transmitting ($CATXP seen), waiting for $CAXST"
    AWAITING_ACK = "transmitted, waiting for $CAACK of every frame"


class TxInput(enum.Enum):
    START = "a queued request is started: $CCCYC written"
    CYCLE_ECHO = "$CACYC echo of our $CCCYC"
    DATA_REQUEST = "$CADRQ from our modem for our destination"
    CYCLE_INIT = "$CATXP/$CATXF/$CAXST of the FSK cycle-init mini-packet (rate 0, before the first $CADRQ)"
    TX_START = "$CATXP"
    TX_END = "$CATXF"
    SENT = "$CAXST mode 0, no ack requested"
    SENT_AWAIT_ACK = "$CAXST mode 0, ack requested"
    ACK = "$CAACK for a frame, more frames unacknowledged"
    ALL_ACKED = "$CAACK for the last unacknowledged frame"
    NOT_SENT = "$CAXST with a failure mode (FETs hot, extsync timeout, inhibited, data timeout)"
    DATA_TIMEOUT = "$CAERR,<time>,DATA_TIMEOUT,<frame>"
    MODEM_ERROR = "$CCCYC refused ($CAERR) or unanswered after its retries"
    TIMEOUT = "the cycle or ack deadline passed"
    ABORT = "disconnected or the modem rebooted"
    WITHDRAWN = "$CADRQ too late for our TDMA slot: answered with no data, the request back in the queue"


TX_TRANSITIONS: dict[tuple[Tx, TxInput], Tx] = {
    (Tx.IDLE, TxInput.START): Tx.CYCLE_SENT,
    (Tx.CYCLE_SENT, TxInput.CYCLE_ECHO): Tx.SERVING_DATA,
    (Tx.CYCLE_SENT, TxInput.DATA_REQUEST): Tx.SERVING_DATA,  # the echo was lost but the modem already asks for data
    (Tx.CYCLE_SENT, TxInput.MODEM_ERROR): Tx.IDLE,
    (Tx.CYCLE_SENT, TxInput.TIMEOUT): Tx.IDLE,
    (Tx.CYCLE_SENT, TxInput.DATA_TIMEOUT): Tx.IDLE,
    (Tx.CYCLE_SENT, TxInput.ABORT): Tx.IDLE,
    (Tx.CYCLE_SENT, TxInput.WITHDRAWN): Tx.IDLE,
    (Tx.SERVING_DATA, TxInput.CYCLE_INIT): Tx.SERVING_DATA,  # UG flow A: FSK announces the cycle in its own packet
    (Tx.SERVING_DATA, TxInput.DATA_REQUEST): Tx.SERVING_DATA,  # the next frame (PSK: one $CADRQ per frame)
    (Tx.SERVING_DATA, TxInput.TX_START): Tx.ON_AIR,
    (Tx.SERVING_DATA, TxInput.TX_END): Tx.ON_AIR,  # $CATXP was lost
    (Tx.SERVING_DATA, TxInput.SENT): Tx.IDLE,  # $CATXP and $CATXF were lost
    (Tx.SERVING_DATA, TxInput.SENT_AWAIT_ACK): Tx.AWAITING_ACK,
    (Tx.SERVING_DATA, TxInput.NOT_SENT): Tx.IDLE,
    (Tx.SERVING_DATA, TxInput.DATA_TIMEOUT): Tx.IDLE,
    (Tx.SERVING_DATA, TxInput.TIMEOUT): Tx.IDLE,
    (Tx.SERVING_DATA, TxInput.ABORT): Tx.IDLE,
    (Tx.SERVING_DATA, TxInput.WITHDRAWN): Tx.IDLE,
    (Tx.ON_AIR, TxInput.TX_END): Tx.ON_AIR,
    (Tx.ON_AIR, TxInput.SENT): Tx.IDLE,
    (Tx.ON_AIR, TxInput.SENT_AWAIT_ACK): Tx.AWAITING_ACK,
    (Tx.ON_AIR, TxInput.NOT_SENT): Tx.IDLE,
    (Tx.ON_AIR, TxInput.TIMEOUT): Tx.IDLE,  # reported done if $CATXF was seen, else failed
    (Tx.ON_AIR, TxInput.ABORT): Tx.IDLE,
    (Tx.AWAITING_ACK, TxInput.ACK): Tx.AWAITING_ACK,
    (Tx.AWAITING_ACK, TxInput.ALL_ACKED): Tx.IDLE,
    (Tx.AWAITING_ACK, TxInput.TIMEOUT): Tx.IDLE,
    (Tx.AWAITING_ACK, TxInput.ABORT): Tx.IDLE,
}


# --- assembling one received packet (UG flows A-C receiver side; UG p.17, p.60) ------------------------------------


class Rx(enum.Enum):
    """The receive machine's states (RX_TRANSITIONS)."""

    IDLE = "idle"
    PACKET = "a packet is being reported"


class RxInput(enum.Enum):
    DETECT = "$CARXP (start of a packet)"
    CONTENT = "$CACYC, $CARXD, $CAMSG, $CAACK, $CAMPA/$CAMPR, $CAMUA/$CAMUR of a received packet"
    STATS = "$CACST (closes the packet)"
    TIMEOUT = "no $CACST within rx_timeout_s"
    ABORT = "disconnected"


RX_TRANSITIONS: dict[tuple[Rx, RxInput], Rx] = {
    (Rx.IDLE, RxInput.DETECT): Rx.PACKET,
    (Rx.IDLE, RxInput.CONTENT): Rx.PACKET,  # RXP=0: no $CARXP; the first content line opens the packet
    (Rx.IDLE, RxInput.STATS): Rx.IDLE,  # a $CACST alone: reported as a packet with no content
    (Rx.PACKET, RxInput.CONTENT): Rx.PACKET,
    (Rx.PACKET, RxInput.DETECT): Rx.PACKET,  # the previous packet never got its $CACST: reported incomplete
    (Rx.PACKET, RxInput.STATS): Rx.IDLE,
    (Rx.PACKET, RxInput.TIMEOUT): Rx.IDLE,  # reported incomplete
    (Rx.PACKET, RxInput.ABORT): Rx.IDLE,
    (Rx.IDLE, RxInput.ABORT): Rx.IDLE,
}


def step(table: dict, state, event, machine: str):
    """The next state, or `LocalProtocolError` naming the machine, the state and the input."""
    try:
        return table[(state, event)]
    except KeyError:
        raise LocalProtocolError(f"{machine}: no transition from {state.name} on {event.name}") from None


__all__ = ["LocalProtocolError", "Link", "LinkInput", "LINK_TRANSITIONS", "HANDSHAKE_STEPS", "Tx", "TxInput", "TX_TRANSITIONS",
           "Rx", "RxInput", "RX_TRANSITIONS", "step"]
