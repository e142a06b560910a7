"""The Fetch model: converter from the gymnasium-robotics Fetch MJCF (a copy in mjcf/) to a
Drake URDF (convert_fetch.py)."""
