specificationVersion: jobtemplate-2023-09
extensions:
  - TASK_CHUNKING
name: "shapecomp: {{Param.ShotName}}"
description: >
  Reshades a shot's edited normals with shapecomp: each chunk of frames is reconstructed
  once (the environments file of each frame is the hand-over), then recomposited. Frame
  patterns use #### (or %04d) for the frame number, as the shapecomp CLI does.
parameterDefinitions:
  - name: ShotName
    type: STRING
    default: shot
  - name: Passes
    type: STRING
    description: The passes of each frame, a frame pattern (passes.####.exr).
  - name: Modified
    type: STRING
    description: The edited normals of each frame, a frame pattern (their Normal pass is read).
  - name: Camera
    type: STRING
    default: ""
    description: >
      The camera JSON (one file for the shot, or a frame pattern). Empty for none: the
      normals are then camera space and the view orthographic (V-Ray's VRayNormals are
      camera space; Blender's world-space normals need the camera).
  - name: Environments
    type: STRING
    description: Where each frame's environments go, a frame pattern (env.####.exr).
  - name: Output
    type: STRING
    description: Where each recomposited frame goes, a frame pattern (out.####.exr).
  - name: Frames
    type: STRING
    default: "1-10"
    description: The frames, as an OpenJD range expression (1-100, 1-100:2, 1,5,9).
  - name: ChunkSize
    type: INT
    default: 10
    minValue: 1
    description: Frames per task.
  - name: Shapecomp
    type: STRING
    default: shapecomp
    description: The shapecomp executable (a name on the worker's PATH, or a path).
steps:
  - name: Reconstruct
    parameterSpace:
      taskParameterDefinitions:
        - name: Frames
          type: CHUNK[INT]
          range: "{{Param.Frames}}"
          chunks:
            defaultTaskCount: "{{Param.ChunkSize}}"
            rangeConstraint: NONCONTIGUOUS
    script:
      actions:
        onRun:
          command: "{{Param.Shapecomp}}"
          args:
            - reconstruct
            - "{{Param.Passes}}"
            - --modified
            - "{{Param.Modified}}"
            - --camera
            - "{{Param.Camera}}"
            - --frames
            - "{{Task.Param.Frames}}"
            - -o
            - "{{Param.Environments}}"
  - name: Recomposite
    dependencies:
      - dependsOn: Reconstruct
    parameterSpace:
      taskParameterDefinitions:
        - name: Frames
          type: CHUNK[INT]
          range: "{{Param.Frames}}"
          chunks:
            defaultTaskCount: "{{Param.ChunkSize}}"
            rangeConstraint: NONCONTIGUOUS
    script:
      actions:
        onRun:
          command: "{{Param.Shapecomp}}"
          args:
            - recomposite
            - "{{Param.Passes}}"
            - --modified
            - "{{Param.Modified}}"
            - --camera
            - "{{Param.Camera}}"
            - --environments
            - "{{Param.Environments}}"
            - --frames
            - "{{Task.Param.Frames}}"
            - -o
            - "{{Param.Output}}"
