"""characters: glTF characters read into arrays, a mannequin skinned onto any skeleton, joint matching
and retargeting of any motion onto any skeleton (numpy; the usd stage writes the assets)."""
