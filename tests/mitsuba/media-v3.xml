<?xml version="1.0"?>
<!-- A Mitsuba 3 scene of media where Mitsuba users put them: files found through <path>,
     a moment integrator around volpath, smoke inside an OBJ sphere with a null BSDF,
     a thin glass shell around it, and a grid placed by to_world (Mitsuba 3 fills the unit
     cube, mapped by to_world) inside a cube, with an RGB albedo grid placed the same way.
     tests/mitsuba.rs renders it with path and the beam estimate. -->
<scene version="3.0.0">
    <path value="assets"/>
    <integrator type="moment">
        <integrator type="volpath">
            <integer name="max_depth" value="4"/>
        </integrator>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0, 1.2, -4" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="4"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="24"/>
            <integer name="height" value="16"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <medium type="homogeneous" id="smoke">
        <float name="sigma_t" value="1.5"/>
        <float name="albedo" value="0.8"/>
        <phase type="hg">
            <float name="g" value="0.4"/>
        </phase>
    </medium>
    <medium type="heterogeneous" id="puff">
        <volume name="sigma_t" type="gridvolume">
            <string name="filename" value="puff.vol"/>
            <transform name="to_world">
                <translate x="0.4" y="0" z="-0.5"/>
            </transform>
        </volume>
        <volume name="albedo" type="gridvolume">
            <string name="filename" value="puff-albedo.vol"/>
            <transform name="to_world">
                <translate x="0.4" y="0" z="-0.5"/>
            </transform>
        </volume>
        <float name="scale" value="3"/>
    </medium>
    <shape type="obj">
        <string name="filename" value="sphere.obj"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world">
            <scale value="0.5"/>
            <translate x="-0.8" y="0.6" z="0"/>
        </transform>
        <bsdf type="null"/>
        <ref name="interior" id="smoke"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="-0.8" y="0.6" z="0"/>
        <float name="radius" value="0.56"/>
        <bsdf type="thindielectric">
            <float name="int_ior" value="1.5"/>
        </bsdf>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale value="0.5"/>
            <translate x="0.9" y="0.5" z="0"/>
        </transform>
        <bsdf type="null"/>
        <ref name="interior" id="puff"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world">
            <scale value="3"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.6"/>
            </bsdf>
        </bsdf>
    </shape>
    <emitter type="point">
        <point name="position" x="0" y="2.5" z="-1"/>
        <rgb name="intensity" value="12"/>
    </emitter>
</scene>
