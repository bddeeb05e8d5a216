"""Tracks (centreline + widths), racelines and the Frenet frame."""
from envs.tracks.io import TrackFileError, read_centerline, read_raceline
from envs.tracks.track import BUILTIN_TRACKS, Raceline, Track, load_track

__all__ = ["TrackFileError", "read_centerline", "read_raceline", "BUILTIN_TRACKS", "Raceline", "Track", "load_track"]
