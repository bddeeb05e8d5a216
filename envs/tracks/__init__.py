"""Tracks (centreline + widths), racelines and the Frenet frame."""
from envs.tracks.io import TrackFileError, TrackWarning, read_centerline, read_raceline
from envs.tracks.track import BUILTIN_TRACKS, RACELINE_SPEEDS, Raceline, Track, load_track

__all__ = ["TrackFileError", "TrackWarning", "read_centerline", "read_raceline", "BUILTIN_TRACKS", "RACELINE_SPEEDS",
           "Raceline", "Track", "load_track"]
