openapi: 3.1.0
info:
  title: heightcut
  description: Decompose a triangle mesh into height-field pieces for multi-piece molds and 3-axis milling (Herholz, Matusik,
    Alexa 2015). Upload a mesh, create a job, poll it, download the pieces. All errors are application/problem+json (RFC 9457).
  license:
    name: GPL-3.0-or-later
    identifier: GPL-3.0-or-later
  version: 1.0.0
paths:
  /healthz:
    get:
      tags:
      - health
      summary: Liveness
      operationId: healthz
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
  /readyz:
    get:
      tags:
      - health
      summary: 'Readiness: database, storage, workers'
      operationId: readyz
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '503':
          description: Not ready.
          content:
            application/problem+json:
              schema: &id001
                $ref: '#/components/schemas/ProblemModel'
  /v1/meshes:
    post:
      tags:
      - meshes
      summary: Upload a mesh
      description: 201 with the new mesh; 200 with the mesh stored before when this key uploaded the same bytes.
      operationId: upload_mesh
      requestBody:
        description: The mesh file, as the raw body (any Content-Type, e.g. model/stl, application/octet-stream) or as multipart/form-data
          with a part named `file`. The format is sniffed from the bytes. At most HEIGHTCUT_MAX_UPLOAD_BYTES (default 200
          MB), checked while streaming.
        content:
          application/octet-stream:
            schema:
              type: string
              format: binary
          multipart/form-data:
            schema:
              properties:
                file:
                  type: string
                  format: binary
              additionalProperties: false
              type: object
              required:
              - file
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshOut'
        '200':
          description: 'The same bytes were uploaded before: that mesh.'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshOut'
        '400':
          description: Empty or malformed body.
          content:
            application/problem+json:
              schema: *id001
        '413':
          description: Larger than the upload limit or the key's storage quota.
          content:
            application/problem+json:
              schema: *id001
        '415':
          description: Not a known mesh format.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Unparsable, no triangles, non-finite, over the triangle cap.
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
      security:
      - apiKey: []
  /v1/meshes/{mesh_id}:
    get:
      tags:
      - meshes
      summary: A mesh's summary
      operationId: get_mesh
      security:
      - apiKey: []
      parameters:
      - name: mesh_id
        in: path
        required: true
        schema:
          type: string
          title: Mesh Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshOut'
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
    delete:
      tags:
      - meshes
      summary: Delete a mesh and its file
      description: Frees the key's storage quota. Jobs that ran on it keep their results.
      operationId: delete_mesh
      security:
      - apiKey: []
      parameters:
      - name: mesh_id
        in: path
        required: true
        schema:
          type: string
          title: Mesh Id
      responses:
        '204':
          description: Successful Response
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '409':
          description: A queued or running job uses it.
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/samples:
    get:
      tags:
      - meshes
      summary: Names of the sample meshes
      operationId: list_samples
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                additionalProperties:
                  items:
                    type: string
                  type: array
                type: object
                title: Response List Samples
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
      security:
      - apiKey: []
  /v1/samples/{name}:
    get:
      tags:
      - meshes
      summary: Download a sample mesh
      operationId: get_sample
      security:
      - apiKey: []
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      responses:
        '200':
          description: Successful Response
          content:
            model/obj:
              schema:
                type: string
                format: binary
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs:
    post:
      tags:
      - jobs
      summary: Create a job
      description: JSON `{mesh_id, params, callback_url}`, or multipart with the mesh as `file` and `params` as a JSON string
        (upload and job in one call). An `Idempotency-Key` header replays the first response for the same key and body; the
        same key with another body is refused with 422.
      operationId: create_job
      security:
      - apiKey: []
      parameters:
      - name: idempotency-key
        in: header
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 200
          - type: 'null'
          title: Idempotency-Key
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '400':
          description: Malformed body.
          content:
            application/problem+json:
              schema: *id001
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '413':
          description: Upload larger than the limit.
          content:
            application/problem+json:
              schema: *id001
        '415':
          description: Not a known mesh format.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Invalid params or mesh, or idempotency key reused.
          content:
            application/problem+json:
              schema: *id001
        '429':
          description: Too many active jobs for this key.
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobCreate'
          multipart/form-data:
            schema:
              type: object
              required:
              - file
              additionalProperties: false
              properties:
                file:
                  type: string
                  format: binary
                  description: The mesh file.
                params:
                  type: string
                  description: JobParams as a JSON string (JobForm).
                callback_url:
                  type: string
                  format: uri
                  maxLength: 2000
    get:
      tags:
      - jobs
      summary: List jobs, newest first
      operationId: list_jobs
      security:
      - apiKey: []
      parameters:
      - name: status
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - succeeded
            - failed
            - canceled
            type: string
          - type: 'null'
          title: Status
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 200
          minimum: 1
          default: 20
          title: Limit
      - name: cursor
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 500
          - type: 'null'
          title: Cursor
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '400':
          description: Bad cursor.
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs/{job_id}:
    get:
      tags:
      - jobs
      summary: A job's status, progress and artifacts
      operationId: get_job
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '304':
          description: Not modified (If-None-Match).
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
    delete:
      tags:
      - jobs
      summary: Delete a job and its files
      operationId: delete_job
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '204':
          description: Successful Response
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs/{job_id}/cancel:
    post:
      tags:
      - jobs
      summary: Cancel a job
      description: A queued job is canceled at once; a running one is stopped by its worker within seconds.
      operationId: cancel_job
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '409':
          description: The job already finished.
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs/{job_id}/report:
    get:
      tags:
      - jobs
      summary: report.json of a finished job
      operationId: get_report
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: report.json (see Report).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Report'
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs/{job_id}/artifacts/{name}:
    get:
      tags:
      - jobs
      summary: Download one artifact
      operationId: get_artifact
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      - name: if-none-match
        in: header
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          title: If-None-Match
      responses:
        '200':
          description: The file, streamed.
          content:
            application/octet-stream:
              schema:
                type: string
                format: binary
        '304':
          description: Not modified.
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
  /v1/jobs/{job_id}/bundle.zip:
    get:
      tags:
      - jobs
      summary: All artifacts as one zip
      operationId: get_bundle
      security:
      - apiKey: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: The zip.
          content:
            application/zip:
              schema:
                type: string
                format: binary
        '404':
          description: Not found (or owned by another key).
          content:
            application/problem+json:
              schema: *id001
        '401':
          description: Missing or invalid API key.
          content:
            application/problem+json:
              schema: *id001
        '503':
          description: Job database unavailable; retry after Retry-After seconds.
          content:
            application/problem+json:
              schema: *id001
        '422':
          description: Validation Error
          content:
            application/problem+json:
              schema: *id001
components:
  schemas:
    ArtifactOut:
      properties:
        name:
          type: string
          title: Name
        media_type:
          type: string
          title: Media Type
        size:
          type: integer
          title: Size
        sha256:
          type: string
          title: Sha256
        url:
          type: string
          format: uri-reference
          title: Url
      type: object
      required:
      - name
      - media_type
      - size
      - sha256
      - url
      title: ArtifactOut
    BBox:
      properties:
        min:
          items:
            type: number
          type: array
          title: Min
          description: Minimum corner, input units.
        max:
          items:
            type: number
          type: array
          title: Max
          description: Maximum corner, input units.
      type: object
      required:
      - min
      - max
      title: BBox
    Health:
      properties:
        status:
          type: string
          title: Status
        checks:
          additionalProperties: true
          type: object
          title: Checks
          default: {}
      type: object
      required:
      - status
      title: Health
    JobList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/JobOut'
          type: array
          title: Items
        next_cursor:
          anyOf:
          - type: string
          - type: 'null'
          title: Next Cursor
          description: Pass as `cursor` for the next page; null on the last page.
      type: object
      required:
      - items
      - next_cursor
      title: JobList
    JobOut:
      properties:
        id:
          type: string
          title: Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - failed
          - canceled
          title: Status
        mesh_id:
          type: string
          title: Mesh Id
        params:
          $ref: '#/components/schemas/JobParams'
        progress:
          $ref: '#/components/schemas/ProgressOut'
        attempts:
          type: integer
          title: Attempts
          description: Attempts started (a worker that died counts).
        created_at:
          type: string
          format: date-time
          title: Created At
          examples:
          - '2026-12-15T20:31:07.123Z'
        started_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-15T20:31:07.123Z'
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-15T20:31:07.123Z'
          - type: 'null'
          title: Finished At
        error:
          anyOf:
          - $ref: '#/components/schemas/ProblemModel'
          - type: 'null'
        artifacts:
          items:
            $ref: '#/components/schemas/ArtifactOut'
          type: array
          title: Artifacts
          default: []
        callback_url:
          anyOf:
          - type: string
          - type: 'null'
          title: Callback Url
        callback_status:
          anyOf:
          - type: string
          - type: 'null'
          title: Callback Status
        from_job:
          anyOf:
          - type: string
          - type: 'null'
          title: From Job
        verdict:
          anyOf:
          - $ref: '#/components/schemas/VerdictOut'
          - type: 'null'
          description: 'Of a succeeded job: whether the mold can be made. A job that ran to the end succeeds either way; read
            this.'
        links:
          additionalProperties:
            type: string
            format: uri-reference
          type: object
          title: Links
          description: self, cancel; report and bundle once succeeded.
      type: object
      required:
      - id
      - status
      - mesh_id
      - params
      - progress
      - attempts
      - created_at
      - started_at
      - finished_at
      - links
      title: JobOut
    JobParams:
      properties:
        mode:
          type: string
          enum:
          - mold
          - mill
          - print
          title: Mode
          description: 'mold: C1, C2 and the shell constraint, mold pieces; mill: C1 and C2 only, height-field parts with
            flat backs; print: limited overhang (Sec. 8.5, Eq. 17-18), printable parts with planar bases.'
          default: mold
        overhang_angle:
          type: number
          maximum: 89.0
          minimum: 1.0
          title: Overhang Angle
          description: 'print mode: largest overhang printed without support, degrees from the horizontal.'
          default: 45.0
        direction_budget:
          type: integer
          maximum: 5000.0
          minimum: 6.0
          title: Direction Budget
          description: Directions sampled on the Gauss sphere (Sec. 4.3); also accepted as `directions`.
          default: 600
        adaptive_fraction:
          type: number
          maximum: 0.9
          minimum: 0.0
          title: Adaptive Fraction
          description: Share of the budget spent near area maxima.
          default: 0.3
        gamma:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Gamma
          description: Relaxation threshold, projected area, unit cube (Sec. 4.1).
          default: 0.05
        label_cost:
          type: number
          maximum: 1000000000.0
          minimum: 0.0
          title: Label Cost
          description: Cost lambda per label used, unit cube (Sec. 5.1).
          default: 1000.0
        restarts:
          type: integer
          maximum: 64.0
          minimum: 1.0
          title: Restarts
          description: Alpha-expansion restarts with random label orders (Sec. 5.2).
          default: 4
        max_sweeps:
          type: integer
          maximum: 100.0
          minimum: 1.0
          title: Max Sweeps
          description: Expansion sweeps per restart at most.
          default: 8
        seed:
          type: integer
          maximum: 4294967295.0
          minimum: 0.0
          title: Seed
          description: Seed of every random choice.
          default: 0
        min_set_area:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Min Set Area
          description: Drop face sets smaller than this when covered elsewhere (unit cube area).
          default: 0.001
        arap_iterations:
          type: integer
          maximum: 500.0
          minimum: 0.0
          title: Arap Iterations
          description: ARAP iteration cap (Sec. 6.4).
          default: 30
        arap_tol:
          type: number
          maximum: 1.0
          exclusiveMinimum: 0.0
          title: Arap Tol
          description: ARAP stop on relative energy change.
          default: 1.0e-05
        wall_thickness:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Wall Thickness
          description: Mold wall beyond the cast, input units (default 10% of the bbox diagonal).
        repair_rounds:
          type: integer
          maximum: 10.0
          minimum: 0.0
          title: Repair Rounds
          description: 'While the deformation leaves faces farther from the input than max_deviation, those faces and the
            flipped islands of segments still no height field are taken out of their face sets and the labeling re-optimised,
            at most this many times (default 2; meshes up to 100,000 faces; 0: off).'
          default: 2
        removal_rounds:
          type: integer
          maximum: 5.0
          minimum: 0.0
          title: Removal Rounds
          description: 'Mold mode: while pieces are blocked by the cast or segments are no height field after deformation,
            the faces of the blocked pieces leave every direction''s face set along which their ray hits the surface, the
            folded segments'' flipped islands leave the sets where they are flipped, and the labeling is re-optimised, deformed
            and built again: at most this many times, and only while each round is better (fewer stuck, overlapping, folded
            or shell-violating pieces); the best result is kept. The first round re-optimises the whole labeling, later ones
            only near the pieces still to fix. Meshes over 100,000 faces run no round (memory).'
          default: 2
        target_size:
          anyOf:
          - type: number
            maximum: 10000000.0
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Target Size
          description: 'Scale the input about the origin so that its longest bounding-box side is this long (in `unit`) before
            anything else; mesh.ply and every output are then in that scale, and stroke points refer to it. Default: the input''s
            own size.'
        max_deviation:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Max Deviation
          description: Largest distance admitted between the input and the cast, both ways, input units (default 1% of the
            bbox diagonal; at most the diagonal). A result beyond it is not manufacturable.
        contact_width:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Contact Width
          description: Width of the contact walls between neighbouring mold pieces, along the surface normal at the seam,
            input units (default a fifth of the wall thickness; narrower where a seam bends).
        piece_back:
          type: string
          enum:
          - plane
          - shell
          - mixed
          title: Piece Back
          description: 'Mold mode: each piece is its cavity surface and contact walls swept along its direction to a flat
            back wall_thickness beyond its highest point (plane: a block that lies flat on a machine bed), or swept by wall_thickness
            only (shell: less material, for printing); mixed: flat backs, and a shell back for a piece whose flat back reaches
            into the cast or another piece where that frees pieces.'
          default: mixed
        accessibility:
          type: string
          enum:
          - 'off'
          - exclude
          title: Accessibility
          description: 'Mold mode, experimental: exclude takes every face out of a direction''s face sets when its ray along
            that direction hits the surface farther than the deviation tolerance (global accessibility, Sec. 3.4) before the
            labeling; off (default) leaves them to the verdict''s removal check.'
          default: 'off'
        seam_cost:
          type: string
          enum:
          - length
          - hidden
          title: Seam Cost
          description: 'Seam cost per edge: its length (Eq. 6), or length times accessibility ** hidden_power so seams hide
            in folds and cavities (ambient occlusion, after Filoscia et al.).'
          default: length
        hidden_power:
          type: number
          maximum: 8.0
          minimum: 0.0
          title: Hidden Power
          description: Exponent of the accessibility weight (hidden seams).
          default: 2.0
        ao_rays:
          type: integer
          maximum: 1024.0
          minimum: 4.0
          title: Ao Rays
          description: Ambient-occlusion rays per face (hidden seams).
          default: 32
        build_volume:
          anyOf:
          - prefixItems:
            - type: number
            - type: number
            - type: number
            type: array
            maxItems: 3
            minItems: 3
          - type: 'null'
          title: Build Volume
          description: 'Largest piece (dx, dy, dz), input units: dz along the piece''s direction, dx and dy across it in either
            order (C4, Sec. 4.2). Face sets are trimmed so that every piece, wall or base included, fits.'
        unit:
          type: string
          enum:
          - mm
          - cm
          - m
          - in
          title: Unit
          description: Unit of the input file's coordinates.
          default: mm
        channels:
          type: boolean
          title: Channels
          description: 'Mold mode: cut a sprue with a funnel from each body''s highest point in pour orientation and an air
            vent from every other persistent local maximum out of the mold (sizes below, in mm whatever the unit). Skipped,
            with a warning, when the sprue is wider than a third of the cast''s smallest side.'
          default: true
        pour_direction:
          anyOf:
          - prefixItems:
            - type: number
            - type: number
            - type: number
            type: array
            maxItems: 3
            minItems: 3
          - type: 'null'
          title: Pour Direction
          description: 'Mold mode: the up direction while the mold is filled (any length but zero). Default: the orientation
            with the fewest air-trapping maxima, ties to the shortest sprue.'
        shrinkage:
          type: number
          maximum: 20.0
          minimum: 0.0
          title: Shrinkage
          description: 'Mold mode: the cast material''s linear shrinkage, per cent: the cavity is the cast scaled by 1 + shrinkage
            / 100 about its bounding-box centre, so that the part shrinks to the input''s size.'
          default: 0.0
        sprue_diameter:
          type: number
          maximum: 1000.0
          exclusiveMinimum: 0.0
          title: Sprue Diameter
          description: Sprue channel diameter, mm.
          default: 6.0
        funnel_diameter:
          type: number
          maximum: 1000.0
          exclusiveMinimum: 0.0
          title: Funnel Diameter
          description: Pour funnel diameter at the top, mm.
          default: 15.0
        vent_diameter:
          type: number
          maximum: 1000.0
          exclusiveMinimum: 0.0
          title: Vent Diameter
          description: Air vent diameter, mm.
          default: 1.5
        vent_persistence:
          type: number
          maximum: 1000000.0
          exclusiveMinimum: 0.0
          title: Vent Persistence
          description: 'A local maximum of the cast gets a vent when the height falls by more than this (mm) before its region
            joins a higher one (topological persistence): noise makes no vents.'
          default: 1.0
        flanges:
          type: boolean
          title: Flanges
          description: 'Mold mode: flanges (two lugs meeting in the contact wall''s plane, a bolt hole through both) spread
            along the seams between neighbouring pieces, where there is room; the report lists the seams without one (hold
            those pieces with clamps or straps).'
          default: true
        keys:
          type: boolean
          title: Keys
          description: 'Mold mode: registration pins on one piece in sockets of its neighbour, on the flanges and where the
            pieces touch, at least two per pair of pieces where there is room; the report lists the rest.'
          default: true
        key_diameter:
          type: number
          maximum: 100.0
          exclusiveMinimum: 0.0
          title: Key Diameter
          description: Registration pin diameter, mm.
          default: 4.0
        key_clearance:
          type: number
          maximum: 5.0
          minimum: 0.0
          title: Key Clearance
          description: Gap between a pin and its socket, mm.
          default: 0.2
        bolt_diameter:
          type: number
          maximum: 100.0
          exclusiveMinimum: 0.0
          title: Bolt Diameter
          description: 'Bolt hole diameter through a flange, mm (3.4: M3 clearance).'
          default: 3.4
        no_seam:
          items:
            $ref: '#/components/schemas/Region'
          type: array
          maxItems: 1000
          title: No Seam
          description: Regions no seam may touch (Sec. 5.3); checked for feasibility before segmentation.
        no_deform:
          items:
            $ref: '#/components/schemas/Region'
          type: array
          maxItems: 1000
          title: No Deform
          description: 'Regions kept exactly as they are: only labels they satisfy without deformation, vertices fixed.'
      additionalProperties: false
      type: object
      title: JobParams
      description: Parameters of a heightcut run.
    MeshOut:
      properties:
        id:
          type: string
          title: Id
        sha256:
          type: string
          title: Sha256
          description: sha256 of the uploaded bytes.
        format:
          type: string
          title: Format
          description: 'Format sniffed from the bytes: stl, obj, ply, off, glb, gltf, 3mf.'
        size_bytes:
          type: integer
          title: Size Bytes
        triangles:
          type: integer
          title: Triangles
          description: Triangles after cleaning.
        vertices:
          type: integer
          title: Vertices
        bounding_box:
          $ref: '#/components/schemas/BBox'
        bodies:
          type: integer
          title: Bodies
          description: Connected bodies.
        watertight:
          type: boolean
          title: Watertight
        created_at:
          type: string
          format: date-time
          title: Created At
          examples:
          - '2026-12-15T20:31:07.123Z'
      type: object
      required:
      - id
      - sha256
      - format
      - size_bytes
      - triangles
      - vertices
      - bounding_box
      - bodies
      - watertight
      - created_at
      title: MeshOut
    ProblemModel:
      properties:
        type:
          type: string
          title: Type
          description: URI naming the kind of problem.
        title:
          type: string
          title: Title
        status:
          type: integer
          title: Status
        detail:
          type: string
          title: Detail
        instance:
          anyOf:
          - type: string
          - type: 'null'
          title: Instance
        errors:
          anyOf:
          - items:
              additionalProperties: true
              type: object
            type: array
          - type: 'null'
          title: Errors
          description: Field errors of a refused request body.
      type: object
      required:
      - type
      - title
      - status
      - detail
      title: ProblemModel
      description: RFC 9457 problem details.
    ProgressOut:
      properties:
        stage:
          anyOf:
          - type: string
          - type: 'null'
          title: Stage
          description: queued, load, facesets, segment, deform, mold (or print), repair (removal rounds), export, certify,
            or a final status.
        percent:
          type: number
          maximum: 100.0
          minimum: 0.0
          title: Percent
          description: Progress of the current stage.
        overall_percent:
          type: number
          maximum: 100.0
          minimum: 0.0
          title: Overall Percent
          description: Progress of the whole job, over all stages.
        message:
          anyOf:
          - type: string
          - type: 'null'
          title: Message
        updated_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-15T20:31:07.123Z'
          - type: 'null'
          title: Updated At
      type: object
      required:
      - stage
      - percent
      - overall_percent
      - message
      - updated_at
      title: ProgressOut
    ReasonOut:
      properties:
        check:
          type: string
          title: Check
          description: c1, c2, shell, deviation, watertight, volume, overlap, cast_overlap, cavity, removal (or incomplete).
        detail:
          type: string
          title: Detail
        where:
          additionalProperties: true
          type: object
          title: Where
          description: Segment or piece ids and points (input units).
      type: object
      required:
      - check
      - detail
      - where
      title: ReasonOut
    Region:
      properties:
        name:
          anyOf:
          - type: string
            maxLength: 200
          - type: 'null'
          title: Name
          description: Named in error messages.
        faces:
          items:
            type: integer
            minimum: 0.0
          type: array
          maxItems: 20000000
          title: Faces
          description: Face indices into mesh.ply (the cleaned mesh).
        strokes:
          items:
            $ref: '#/components/schemas/Stroke'
          type: array
          maxItems: 10000
          title: Strokes
      additionalProperties: false
      type: object
      title: Region
      description: 'Faces of a constraint region: explicit indices of mesh.ply and/or brush strokes.'
    Report:
      properties:
        verdict:
          $ref: '#/components/schemas/ReportVerdict'
        schema_version:
          type: integer
          title: Schema Version
          description: Changes when a key is renamed or removed.
        unit:
          type: string
          enum:
          - mm
          - cm
          - m
          - in
          title: Unit
        warnings:
          items:
            type: string
          type: array
          title: Warnings
          description: Plausibility warnings, e.g. a size unlikely for the unit.
        scale:
          additionalProperties:
            type: number
          type: object
          title: Scale
          description: factor applied by target_size and the longest side after it.
        params:
          $ref: '#/components/schemas/JobParams'
        input:
          additionalProperties: true
          type: object
          title: Input
          description: 'The cleaned input: counts, bounding box, bodies, what cleaning removed.'
        facesets:
          additionalProperties: true
          type: object
          title: Facesets
        pieces:
          anyOf:
          - type: integer
          - type: 'null'
          title: Pieces
          description: Segments (mold and mill pieces, or print parts).
        energy:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Energy
          description: 'total (null when a hard constraint is violated), finite_part, seam, label_cost, hard_violations: seam
            edges where Eq. 4 fails or that border a face marked in its set.'
        timings_s:
          additionalProperties:
            type: number
          type: object
          title: Timings S
      additionalProperties: true
      type: object
      required:
      - verdict
      - schema_version
      - unit
      - warnings
      - scale
      - params
      - input
      - facesets
      - timings_s
      title: Report
      description: '``report.json`` (schema_version 2): the verdict first, then what each stage did.

        Sections of stages that did not run are absent; new keys may be added within a version.'
    ReportVerdict:
      properties:
        manufacturable:
          anyOf:
          - type: boolean
          - type: 'null'
          title: Manufacturable
          description: Every check of the outputs passed (report.json's verdict has the measurements); null when the run stopped
            before there was a mold to check.
        reasons:
          items:
            $ref: '#/components/schemas/ReasonOut'
          type: array
          title: Reasons
        measured:
          additionalProperties: true
          type: object
          title: Measured
          description: The numbers behind every check, failed or not.
      type: object
      required:
      - manufacturable
      - reasons
      - measured
      title: ReportVerdict
    Stroke:
      properties:
        points:
          items:
            prefixItems:
            - type: number
            - type: number
            - type: number
            type: array
            maxItems: 3
            minItems: 3
          type: array
          maxItems: 100000
          minItems: 1
          title: Points
          description: Stroke samples (x, y, z), input units.
        radius:
          type: number
          maximum: 1000000000000.0
          exclusiveMinimum: 0.0
          title: Radius
          description: Brush radius, input units.
        metric:
          type: string
          enum:
          - euclidean
          - geodesic
          title: Metric
          description: Face centroids within radius of the stroke in space, or along the surface.
          default: euclidean
      additionalProperties: false
      type: object
      required:
      - points
      - radius
      title: Stroke
      description: A brush stroke selecting faces (Sec. 5.3).
    VerdictOut:
      properties:
        manufacturable:
          anyOf:
          - type: boolean
          - type: 'null'
          title: Manufacturable
          description: Every check of the outputs passed (report.json's verdict has the measurements); null when the run stopped
            before there was a mold to check.
        reasons:
          items:
            $ref: '#/components/schemas/ReasonOut'
          type: array
          title: Reasons
      type: object
      required:
      - manufacturable
      - reasons
      title: VerdictOut
    JobCreate:
      additionalProperties: false
      description: Body of ``POST /v1/jobs`` (JSON form).
      examples:
      - callback_url: https://shop.example.com/hooks/heightcut
        mesh_id: mesh_5f2c8e0a91b3d4e6f7a8
        params:
          direction_budget: 300
          max_deviation: 0.5
          unit: mm
      properties:
        mesh_id:
          maxLength: 64
          minLength: 1
          title: Mesh Id
          type: string
        params:
          $ref: '#/components/schemas/JobParams'
        callback_url:
          anyOf:
          - description: Called with POST on completion, signed per Standard Webhooks (HMAC-SHA256).
            format: uri
            maxLength: 2000
            minLength: 8
            type: string
          - type: 'null'
          default: null
          title: Callback Url
        from_job:
          anyOf:
          - maxLength: 64
            type: string
          - type: 'null'
          default: null
          description: 'A succeeded job on the same mesh: segmentation starts from its labeling (re-run with new constraints).'
          title: From Job
      required:
      - mesh_id
      title: JobCreate
      type: object
    JobForm:
      additionalProperties: false
      description: The form fields of a multipart ``POST /v1/jobs`` besides the file.
      properties:
        params:
          $ref: '#/components/schemas/JobParams'
        callback_url:
          anyOf:
          - description: Called with POST on completion, signed per Standard Webhooks (HMAC-SHA256).
            format: uri
            maxLength: 2000
            minLength: 8
            type: string
          - type: 'null'
          default: null
          title: Callback Url
      title: JobForm
      type: object
    WebhookPayload:
      description: 'The body POSTed to a job''s ``callback_url`` when it finishes (Standard Webhooks headers:

        ``webhook-id``, ``webhook-timestamp``, ``webhook-signature: v1,<base64 HMAC-SHA256>``).'
      properties:
        type:
          enum:
          - job.succeeded
          - job.failed
          - job.canceled
          title: Type
          type: string
        timestamp:
          examples:
          - '2026-12-15T20:31:07.123Z'
          format: date-time
          title: Timestamp
          type: string
        data:
          $ref: '#/components/schemas/JobOut'
      required:
      - type
      - timestamp
      - data
      title: WebhookPayload
      type: object
  securitySchemes:
    apiKey:
      type: http
      description: 'An API key from `heightcut keys create`, sent as `Authorization: Bearer hck_...`.'
      scheme: bearer
      bearerFormat: hck_...
webhooks:
  jobFinished:
    post:
      summary: A job finished
      description: Sent to the job's callback_url once it succeeded, failed or was canceled; retried with backoff until a
        2xx answer. Verify the signature with the secret that `heightcut webhook-secret` prints.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/WebhookPayload'
      responses:
        '200':
          description: Received (any 2xx).
