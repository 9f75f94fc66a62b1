<?xml version="1.0"?>
<!-- A Mitsuba 3 scene (snake_case names): fog filling all space (the sensor's medium), a
     spot light, a PLY mesh moved by a matrix, an emitting sphere, water glass.
     Its hand-written twin: spot-v3.toml. -->
<scene version="3.0.0">
    <default name="spp" value="2"/>
    <integrator type="volpath">
        <integer name="max_depth" value="4"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="y"/>
        <float name="near_clip" value="0.01"/>
        <transform name="to_world">
            <lookat origin="0, 1, -4" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <ref id="fog"/>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="24"/>
            <string name="file_format" value="pfm"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <medium type="homogeneous" id="fog">
        <float name="sigma_t" value="0.5"/>
        <rgb name="albedo" value="0.5, 0.5, 0.25"/>
        <phase type="hg">
            <float name="g" value="0.5"/>
        </phase>
    </medium>
    <bsdf type="conductor" id="metal">
        <rgb name="specular_reflectance" value="0.9"/>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="2"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5"/>
        </bsdf>
    </shape>
    <shape type="ply">
        <string name="filename" value="../../src/scene/testdata/quad_ascii.ply"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world">
            <scale value="2"/>
            <translate x="1" z="0.5"/>
        </transform>
        <ref id="metal"/>
    </shape>
    <shape type="sphere">
        <point name="center" value="-1, 1.5, 1"/>
        <float name="radius" value="0.25"/>
        <emitter type="area">
            <rgb name="radiance" value="5, 4, 3"/>
        </emitter>
    </shape>
    <shape type="sphere">
        <transform name="to_world">
            <scale value="0.5"/>
            <translate value="0.5, 0.5, 0"/>
        </transform>
        <bsdf type="dielectric">
            <string name="int_ior" value="water"/>
        </bsdf>
    </shape>
    <emitter type="spot">
        <transform name="to_world">
            <lookat origin="0, 2, 0" target="0, 0, 0" up="0, 0, 1"/>
        </transform>
        <rgb name="intensity" value="20"/>
        <float name="cutoff_angle" value="30"/>
        <float name="beam_width" value="30"/>
    </emitter>
</scene>
