"""The MAVLink vehicle link: items, dialect, link, mission protocol, conversion, files, upload.

Plan -> ``conversion`` -> ``items`` -> ``protocol`` over a ``link`` (``upload`` ties them);
``files`` writes the same items as WPL, QGroundControl ``.plan`` and GeoJSON; ``geodesy`` maps
the planner's local frame to WGS84.
"""
