"""The affordance memory of RAM: records, their on-disk store and the sources that build them.

- record.py: AffordanceRecord (I_S, task T, 2D waypoints C, object mask, name, source, camera).
- store.py: MemoryStore, the inspectable directory (records table, images, masks, feature caches).
- sources/: robot episodes, HOI sequences and custom clicks -> records (paper section 3.1).
- object_names.py: the object named in a task text ("open the drawer" -> "drawer").
- contact_sheet.py: pictures of records with their waypoints; commands.py: `ram-drake memory ...`.
Imports geometry only, never perception: feature caches are named arrays the store does not interpret.
"""
