"""The capture stage: magnetic trackers and data gloves over serial or TCP, recorded losslessly into takes.

flock.py (Flock of Birds RS-232), birdnet.py (MotionStar over Ethernet), cyberglove.py (CyberGlove):
codecs, resynchronising decoders and host drivers; records.py: the record formats and pose conventions;
journal.py, ports.py, recorder.py, frames.py: the journaled recorder and the journal -> take decoding;
session.py: `impress capture` and the emulated stage; emulators/: the devices on ptys and sockets;
simulate.py: virtual sensors on a Motion (what drives the emulators).
"""
