"""Turning raw demonstrations into affordance records, one module per kind of data (paper section 3.1).

- robot: robot episodes in a DROID-like .npz format (camera, end-effector positions, gripper state);
- hoi: human-object interaction sequences in a HOI4D-like .npz format (hand keypoints, object masks);
- custom: a start and an end pixel clicked on any image.

Each extractor returns an `ExtractedRecord` (what `MemoryStore.append` takes) or raises
`SourceDataError` saying why the data cannot become a record; `ingest_files` runs an extractor over
many files, appending what it can and reporting the rest.
"""
