"""Wire formats: NMEA sentence framing for the Micro-Modem and the bounded bit-packed message codec (to come)."""
