"""The Fetch model: converter from the gymnasium-robotics Fetch MJCF (the installed package's
files) to a Drake URDF (convert_fetch.py)."""
