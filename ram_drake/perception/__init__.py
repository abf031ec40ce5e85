"""RAM perception as a library: plain numpy/torch over arrays, no Drake.

- features/: FeatureBackend (dense_features, global_embedding, text_embedding, image_text_score,
  name, settings_key) and make_backend("default" | "clip" | "dift" | "dinov2" | "sd_dinov2").
- memory_features: ensure_memory_features(store, backend) caches each record's features once in the
  store (namespace = feature_namespace(backend)); MemoryFeatures reads them for queries (MemoryRows:
  what retrieval reads of a memory, with an EmbeddingIndex per task).
- index: EmbeddingIndex (top-k global embeddings: exact, or faiss IVF re-scored exactly, above
  EXACT_SEARCH_LIMIT rows) and RowFile (float32 rows read by pread).
- scaled_memory: ScaledMemory, a memory of any size made from a small one's features (perf, tests).
- retrieval: parse_instruction, retrieve (task retrieval -> shortlist -> semantic filter -> IMD
  geometric retrieval, each switchable in RetrievalConfig) -> RetrievalResult.
- transfer: choose_source (the cycle-consistent best of the top-ranked records), transfer_affordance
  (dense correspondence of the contact, the trajectory matched or carried over as displacements,
  RANSAC line in any orientation) -> Affordance2D.
- lifting: lift_affordance (depth, crop, normals, KMeans, the support's normal, perspective choice)
  -> Affordance3D.
- pipeline: RamPerception(store, backend)(rgb, depth, intrinsics, instruction, mask, up_C) ->
  PerceptionResult; perceive_object_centric runs it on a full camera image as the robot does.
- commands: `ram-drake transfer` and `ram-drake perf perception`.
Pixels are (u, v), u right, v down; 3D results are in the camera frame C (x right, y down, z forward).
"""
